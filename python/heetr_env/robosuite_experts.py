"""Scripted experts for the robosuite tasks: phase machines on the privileged sim state.

Every expert drives the Panda's OSC_POSE controller (7-d deltas: position 1.0 = 0.05 m,
axis-angle 1.0 = 0.5 rad, gripper -1 open / +1 close) with P-control towards a waypoint and an
orientation target "gripper pointing down, rotated by yaw about world z". `act(obs)` is
idempotent within one env step (the server may ask twice), and `reset(obs)` starts a new
episode. Object poses come from the sim (`env.sim.data`), not from the learner's observation.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation as R

POS_SCALE = 0.05  # metres per unit action
ROT_SCALE = 0.5  # radians per unit action
DOWN = R.from_euler("x", np.pi)  # gripper pointing down; the fingers close along the site x axis,
# so "yaw" below is the direction in which the fingers close


def yaw_of_quat_xyzw(q) -> float:
    """Yaw of a body's x axis about world z."""
    m = R.from_quat(q).as_matrix()
    return float(np.arctan2(m[1, 0], m[0, 0]))


def wrap(a: float, period: float) -> float:
    """a folded into [-period/2, period/2)."""
    return float((a + period / 2) % period - period / 2)


class Expert:
    name = "base"
    release_phase = 99  # the phase that opens the gripper on purpose (no regrasp from there)

    def __init__(self, env):
        self.env = env
        self.robot = env.robots[0]
        self._cache_t = None
        self._cache_a = None

    # --- sim state -------------------------------------------------------------------------
    def eef_pos(self) -> np.ndarray:
        return np.array(self.env.sim.data.site_xpos[self.robot.eef_site_id["right"]])

    def eef_rot(self) -> R:
        return R.from_matrix(np.array(self.env.sim.data.site_xmat[self.robot.eef_site_id["right"]]).reshape(3, 3))

    def body_pos(self, name: str) -> np.ndarray:
        return np.array(self.env.sim.data.body_xpos[self.env.sim.model.body_name2id(name)])

    def body_quat_xyzw(self, name: str) -> np.ndarray:
        q = np.array(self.env.sim.data.body_xquat[self.env.sim.model.body_name2id(name)])  # wxyz
        return np.array([q[1], q[2], q[3], q[0]])

    def grip_width(self) -> float:
        q = self.env.sim.data.qpos[self.robot._ref_gripper_joint_pos_indexes["right"]]
        return float(q[0] - q[1])

    # --- control ---------------------------------------------------------------------------
    def action(self, target, yaw: float, grip: float, gain: float = 1.0, max_pos: float = 1.0, ki: float = 0.0, want: R | None = None) -> np.ndarray:
        """P(I) step towards `target` with the gripper down at `yaw` (or at orientation `want`)."""
        a = np.zeros(7)
        err = np.asarray(target) - self.eef_pos()
        if ki > 0.0:  # integral term against the OSC's steady-state error (contacts, gravity)
            self.ierr = np.clip(getattr(self, "ierr", np.zeros(3)) + err, -0.5, 0.5)
            err = err + ki * self.ierr
        a[:3] = np.clip(gain * err / POS_SCALE, -max_pos, max_pos)
        if want is None:
            want = R.from_euler("z", yaw) * DOWN
        err = (want * self.eef_rot().inv()).as_rotvec()
        a[3:6] = np.clip(0.8 * err / ROT_SCALE, -1.0, 1.0)
        a[6] = grip
        return a

    def near(self, target, xy: float, z: float) -> bool:
        d = np.asarray(target) - self.eef_pos()
        return bool(np.linalg.norm(d[:2]) < xy and abs(d[2]) < z)

    def yaw_err(self, yaw: float) -> float:
        m = self.eef_rot().as_matrix()
        cur = np.arctan2(m[1, 0], m[0, 0])
        return abs(wrap(cur - yaw, 2 * np.pi))

    # --- episode ---------------------------------------------------------------------------
    def reset(self, obs) -> None:
        self.phase = 0
        self.count = 0
        self.mem = {}
        self.retries = 0
        self.ierr = np.zeros(3)
        self._cache_t = None
        self.yaw0 = float(np.arctan2(self.eef_rot().as_matrix()[1, 0], self.eef_rot().as_matrix()[0, 0]))

    def act(self, obs) -> np.ndarray:
        t = int(self.env.timestep)
        if self._cache_t == t and self._cache_a is not None:
            return self._cache_a.copy()
        if 3 <= self.phase < self.release_phase and self.grip_width() < 0.003:
            # the fingers closed on nothing (a missed or dropped grasp): start over
            self.phase, self.count, self.mem = 0, 0, {}
            self.retries += 1
        a = np.clip(self.policy(), -1.0, 1.0).astype(np.float64)
        self._cache_t, self._cache_a = t, a
        return a.copy()

    def next_phase(self) -> None:
        self.phase += 1
        self.count = 0
        self.ierr = np.zeros(3)

    def policy(self) -> np.ndarray:  # pragma: no cover - overridden
        raise NotImplementedError

    # --- a shared pick ---------------------------------------------------------------------
    def pick(self, obj_pos, yaw: float, grasp_dz: float, hover: float = 0.08, close_steps: int = 12, xy_tol: float = 0.01, ki: float = 0.0):
        """Phases 0-3 of a top-down pick. Returns an action, or None once the object is lifted."""
        above = obj_pos + np.array([0.0, 0.0, hover])
        grasp = obj_pos + np.array([0.0, 0.0, grasp_dz])
        if self.phase == 0:  # hover above, open, align yaw
            self.count += 1
            if (self.near(above, xy_tol, 0.02) and self.yaw_err(yaw) < 0.08) or self.count > 120:
                self.next_phase()
            return self.action(above, yaw, -1.0, ki=ki)
        if self.phase == 1:  # descend
            self.count += 1
            if self.near(grasp, xy_tol, 0.008) or self.count > 80:
                self.next_phase()
            return self.action(grasp, yaw, -1.0, ki=ki)
        if self.phase == 2:  # close
            self.count += 1
            if self.count >= close_steps:
                self.next_phase()
            return self.action(grasp, yaw, 1.0)
        return None


class LiftExpert(Expert):
    name = "lift"

    def policy(self):
        cube = self.body_pos(self.env.cube.root_body)
        yaw = self.yaw0 + wrap(yaw_of_quat_xyzw(self.body_quat_xyzw(self.env.cube.root_body)) - self.yaw0, np.pi / 2)
        if self.phase <= 2:
            self.mem["yaw"] = yaw
            return self.pick(cube, yaw, -0.005)
        return self.action(cube * 0 + np.r_[self.eef_pos()[:2], cube[2] + 0.20], self.mem.get("yaw", yaw), 1.0)


class StackExpert(Expert):
    name = "stack"
    release_phase = 6

    def policy(self):
        a_body, b_body = self.env.cubeA.root_body, self.env.cubeB.root_body
        ca, cb = self.body_pos(a_body), self.body_pos(b_body)
        if self.phase <= 2:
            yaw = self.yaw0 + wrap(yaw_of_quat_xyzw(self.body_quat_xyzw(a_body)) - self.yaw0, np.pi / 2)
            self.mem["yaw"] = yaw
            self.mem["offset"] = self.eef_pos() - ca
            return self.pick(ca, yaw, -0.005)
        yaw = self.mem["yaw"]
        off = self.mem["offset"]
        top = cb[2] + 0.025 + 0.02  # cubeB half-size + cubeA half-size
        if self.phase == 3:  # lift
            tgt = np.r_[self.eef_pos()[:2], top + 0.06 + off[2]]
            if abs(self.eef_pos()[2] - tgt[2]) < 0.02:
                self.next_phase()
            return self.action(tgt, yaw, 1.0)
        if self.phase == 4:  # over cubeB
            self.count += 1
            tgt = np.r_[cb[:2] + (self.eef_pos()[:2] - ca[:2]), top + 0.05 + off[2]]
            if np.linalg.norm(ca[:2] - cb[:2]) < 0.006 or self.count > 100:
                self.next_phase()
            return self.action(tgt, yaw, 1.0)
        if self.phase == 5:  # lower
            self.count += 1
            tgt = np.r_[cb[:2] + (self.eef_pos()[:2] - ca[:2]), top + 0.003 + off[2]]
            if ca[2] < top + 0.008 or self.count > 60:
                self.next_phase()
            return self.action(tgt, yaw, 1.0, max_pos=0.5)
        if self.phase == 6:  # release
            self.count += 1
            if self.count >= 10:
                self.next_phase()
            return self.action(self.eef_pos(), yaw, -1.0)
        return self.action(np.r_[self.eef_pos()[:2], top + 0.12], yaw, -1.0)


class PickPlaceExpert(Expert):
    """Top-down grasp across the object's narrow side, carry high, lower into the target bin
    quadrant (env.target_bin_placements), release, rise."""

    name = "pick_place"
    release_phase = 6

    def __init__(self, env):
        super().__init__(env)
        obj = [o for o in env.objects if o.name == env.obj_to_use][0]
        self.body = obj.root_body
        m = env.sim.model
        bid = m.body_name2id(self.body)
        geoms = [g for g in range(m.ngeom) if m.geom_bodyid[g] == bid and m.geom_contype[g]]
        self.geom = geoms[0]
        self.half = np.array(m.geom_aabb[self.geom][3:6])
        self.aabb_c = np.array(m.geom_aabb[self.geom][0:3])
        self.oid = env.object_to_id[env.obj_to_use.lower()]
        # the tall, light cereal box swings and slips when carried fast
        self.carry_speed = 0.4 if env.obj_to_use == "Cereal" else 1.0
        self.placement = np.array(env.target_bin_placements[self.oid])

    def reset(self, obs) -> None:
        super().reset(obs)
        # the target quadrant of bin 2 (as env.not_in_bin), shrunk by a margin; aim at the
        # placement moved 5 cm towards the robot base (the far quadrants are at the arm's reach)
        env = self.env
        lo = np.array(env.bin2_pos[:2], dtype=float)
        if self.oid in (0, 2):
            lo[0] -= env.bin_size[0] / 2
        if self.oid < 2:
            lo[1] -= env.bin_size[1] / 2
        hi = lo + np.array(env.bin_size[:2]) / 2
        base = np.array(env.sim.data.body_xpos[env.sim.model.body_name2id(self.robot.robot_model.root_body)])[:2]
        p = self.placement[:2]
        p = p + 0.05 * (base - p) / np.linalg.norm(base - p)
        p = np.clip(p, lo + 0.05, hi - 0.05)
        self.target = np.r_[p, self.placement[2]]

    def geom_frame(self):
        d = self.env.sim.data
        xm = np.array(d.geom_xmat[self.geom]).reshape(3, 3)
        centre = np.array(d.geom_xpos[self.geom]) + xm @ self.aabb_c
        return centre, xm

    def policy(self):
        centre, xm = self.geom_frame()
        hz = float(np.abs(xm[2, :]) @ self.half)  # vertical half extent
        if self.phase <= 2:
            axis = xm[:, 0] if self.half[0] <= self.half[1] else xm[:, 1]  # narrow horizontal axis
            close_angle = float(np.arctan2(axis[1], axis[0]))
            yaw = self.yaw0 + wrap(close_angle - self.yaw0, np.pi)  # fingers close along the site x axis
            top = centre[2] + hz
            grasp_dz = max(top - 0.03, centre[2]) - centre[2]
            self.mem["yaw"] = yaw
            return self.pick(centre, yaw, grasp_dz, hover=hz + 0.06)
        yaw = self.mem["yaw"]
        # carry with the object's bottom 10 cm above the bin floor: clears the walls, and stays
        # low enough for the arm to reach the far quadrants
        if "carry_z" not in self.mem:
            self.mem["carry_z"] = min(self.eef_pos()[2] - (centre[2] - hz) + self.target[2] + 0.10, 1.1)
        carry_z = self.mem["carry_z"]
        if self.phase == 3:  # lift straight up
            tgt = np.r_[self.eef_pos()[:2], carry_z]
            if abs(self.eef_pos()[2] - carry_z) < 0.03:
                self.next_phase()
            return self.action(tgt, yaw, 1.0, max_pos=self.carry_speed)
        off = self.eef_pos()[:2] - centre[:2]
        if self.phase == 4:  # over the target quadrant
            self.count += 1
            tgt = np.r_[self.target[:2] + off, carry_z]
            if np.linalg.norm(centre[:2] - self.target[:2]) < 0.025 or self.count > 150:
                self.next_phase()
            return self.action(tgt, yaw, 1.0, max_pos=self.carry_speed)
        if self.phase == 5:  # lower until the object is just above the bin floor
            self.count += 1
            bottom = centre[2] - hz
            tgt = np.r_[self.target[:2] + off, self.eef_pos()[2] - (bottom - (self.target[2] + 0.025))]
            if bottom < self.target[2] + 0.035 or self.count > 80:
                self.next_phase()
            return self.action(tgt, yaw, 1.0, max_pos=0.6)
        if self.phase == 6:  # release
            self.count += 1
            if self.count >= 8:
                self.next_phase()
            return self.action(self.eef_pos(), yaw, -1.0)
        return self.action(np.r_[self.eef_pos()[:2], self.target[2] + 0.25], yaw, -1.0)


class NutExpert(Expert):
    """Grasp the nut's handle (fingers across it), carry the nut centre over its peg while
    turning the nut to the peg's symmetry, lower it over the peg, release, rise."""

    name = "nut"
    release_phase = 7

    def __init__(self, env):
        super().__init__(env)
        self.nut = [n for n in env.nuts if n.name == env.obj_to_use][0] if hasattr(env, "obj_to_use") else env.nuts[0]
        self.nut_id = env.nut_to_id[self.nut.name.replace("Nut", "").lower()] if hasattr(env, "nut_to_id") else 0
        self.handle_site = env.sim.model.site_name2id(self.nut.important_sites["handle"])
        self.square = "Square" in self.nut.name
        peg_body = env.peg1_body_id if self.nut_id == 0 else env.peg2_body_id
        self.peg = np.array(env.sim.data.body_xpos[peg_body])

    def nut_state(self):
        c = self.body_pos(self.nut.root_body)
        h = np.array(self.env.sim.data.site_xpos[self.handle_site])
        yaw = yaw_of_quat_xyzw(self.body_quat_xyzw(self.nut.root_body))
        return c, h, yaw

    def policy(self):
        c, h, nyaw = self.nut_state()
        if self.phase <= 2:
            yaw = self.yaw0 + wrap(nyaw + np.pi / 2 - self.yaw0, np.pi)  # fingers across the handle
            self.mem["yaw"] = yaw
            out = h - c
            out[2] = 0.0
            grasp = h + 0.01 * out / max(np.linalg.norm(out), 1e-6)  # a little beyond the handle site
            return self.pick(grasp, yaw, 0.012, hover=0.06, close_steps=14, xy_tol=0.005)
        carry_z = 1.05
        if self.phase == 3:
            tgt = np.r_[self.eef_pos()[:2], carry_z]
            if self.eef_pos()[2] > carry_z - 0.03:
                self.next_phase()
                # the nut's target yaw: its handle (nut x axis) towards the robot (-x) keeps the
                # gripper inside the arm's reach above the peg
                if self.square:
                    cands = [np.pi / 2, np.pi, -np.pi / 2]
                    self.mem["nyaw"] = min(cands, key=lambda y: abs(wrap(y - nyaw, 2 * np.pi)))
                else:
                    d = wrap(nyaw - np.pi, 2 * np.pi)
                    self.mem["nyaw"] = np.pi + float(np.clip(d, -np.pi / 3, np.pi / 3))
            return self.action(tgt, self.mem["yaw"], 1.0)
        cur = float(np.arctan2(self.eef_rot().as_matrix()[1, 0], self.eef_rot().as_matrix()[0, 0]))
        dyaw = wrap(self.mem["nyaw"] - nyaw, 2 * np.pi)
        yaw = cur + float(np.clip(dyaw, -0.3, 0.3))
        off = self.eef_pos()[:2] - c[:2]
        if self.phase == 4:  # turn the nut in place
            self.count += 1
            if abs(dyaw) < 0.05 or self.count > 80:
                self.next_phase()
            return self.action(np.r_[self.mem.setdefault("p4", self.eef_pos())[:2], carry_z], yaw, 1.0)
        if self.phase == 5:  # over the peg
            self.count += 1
            tgt = np.r_[self.peg[:2] + off, carry_z]
            if (np.linalg.norm(c[:2] - self.peg[:2]) < 0.005 and abs(dyaw) < 0.05) or self.count > 150:
                self.next_phase()
            return self.action(tgt, yaw, 1.0)
        if self.phase == 6:  # lower around the peg
            self.count += 1
            tgt = np.r_[self.peg[:2] + off, self.eef_pos()[2] - (c[2] - 0.86)]
            if c[2] < 0.875 or self.count > 80:
                self.next_phase()
                self.mem["yaw_end"] = cur
            return self.action(tgt, yaw, 1.0, max_pos=0.5)
        yaw = self.mem["yaw_end"]
        if self.phase == 7:
            self.count += 1
            if self.count >= 8:
                self.next_phase()
            return self.action(self.eef_pos(), yaw, -1.0)
        return self.action(np.r_[self.eef_pos()[:2], carry_z], yaw, -1.0)


class DoorExpert(Expert):
    """Grasp the lever handle from the front, the gripper horizontal and its fingers closing
    vertically across the lever (from above, the hand would hit the door panel); turn the lever
    down along its arc to free the latch; pull along the door's arc about the hinge."""

    name = "door"
    # approach towards -y (the door), fingers closing along world z, site y axis along world x
    FRONT = R.from_matrix(np.array([[0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [-1.0, 0.0, 0.0]]))

    def __init__(self, env):
        super().__init__(env)
        m = env.sim.model
        self.hinge_j = m.joint_name2id(env.door.joints[0])
        self.latch_j = m.joint_name2id(env.door.joints[1]) if env.use_latch else None

    def policy(self):
        d = self.env.sim.data
        handle = np.array(self.env._handle_xpos)
        hinge = np.array(d.xanchor[self.hinge_j])
        theta = float(d.qpos[self.env.hinge_qpos_addr])
        lever = float(d.qpos[self.env.handle_qpos_addr]) if self.latch_j is not None else 0.0
        front = self.FRONT
        if self.phase == 0:  # in front of the handle, turned horizontal, open
            self.count += 1
            tgt = handle + np.array([0.0, 0.10, 0.0])
            ok = np.linalg.norm(tgt - self.eef_pos()) < 0.01
            ang = (front * self.eef_rot().inv()).magnitude()
            if (ok and ang < 0.1) or self.count > 120:
                self.next_phase()
            return self.action(tgt, 0.0, -1.0, want=front)
        if self.phase == 1:  # in, around the lever
            self.count += 1
            tgt = handle + np.array([0.0, 0.005, 0.0])
            if np.linalg.norm(tgt - self.eef_pos()) < 0.008 or self.count > 60:
                self.next_phase()
            return self.action(tgt, 0.0, -1.0, want=front)
        if self.phase == 2:  # close
            self.count += 1
            if self.count >= 10:
                self.next_phase()
            return self.action(handle + np.array([0.0, 0.005, 0.0]), 0.0, 1.0, want=front)
        if self.phase == 3:  # turn the lever down, following its arc about the latch pivot
            self.count += 1
            piv = np.array(d.xanchor[self.latch_j])
            if "r" not in self.mem:
                g = self.eef_pos()
                self.mem["r"] = float(np.hypot(g[0] - piv[0], g[2] - piv[2]))
                self.mem["gy"] = g[1]
            ang = min(lever + 0.45, 1.5)
            r = self.mem["r"]
            tgt = np.array([piv[0] - r * np.cos(ang), self.mem["gy"], piv[2] - r * np.sin(ang)])
            # the hand turns with the lever (about world y)
            want = R.from_euler("y", -lever) * front
            if lever > 1.35 or self.count > 90:
                self.next_phase()
                self.mem["p"] = self.eef_pos()
                self.mem["lever"] = lever
            return self.action(tgt, 0.0, 1.0, want=want)
        # pull along the arc, a little ahead of the door, the hand turning with the door
        p = self.mem["p"]
        rel = p - hinge
        ang = min(theta + 0.15, 0.45)
        c, s_ = np.cos(ang), np.sin(ang)
        tgt = hinge + np.array([c * rel[0] - s_ * rel[1], s_ * rel[0] + c * rel[1], rel[2]])
        want = R.from_euler("z", theta) * R.from_euler("y", -self.mem["lever"]) * front
        return self.action(tgt, 0.0, 1.0, want=want)


def make_expert(task: str, env) -> Expert:
    experts = {
        "Lift": LiftExpert,
        "Stack": StackExpert,
        "PickPlaceCan": PickPlaceExpert,
        "PickPlaceMilk": PickPlaceExpert,
        "PickPlaceBread": PickPlaceExpert,
        "PickPlaceCereal": PickPlaceExpert,
        "NutAssemblySquare": NutExpert,
        "NutAssemblyRound": NutExpert,
        "Door": DoorExpert,
    }
    cls = experts.get(task, LiftlessExpert)
    return cls(env)


class LiftlessExpert(Expert):
    """Placeholder for tasks without a scripted expert yet: holds still."""

    name = "none"

    def policy(self):
        return np.zeros(7)
