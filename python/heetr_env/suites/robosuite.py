"""robosuite 1.5.2 behind the HEETR env protocol (sim-facts.md section 5).

Choices (docs/ENV_PROTOCOL.md, section "robosuite"):
- Panda with the BASIC composite controller (arm OSC_POSE, delta, base frame): 7-d actions in
  [-1, 1], `dx dy dz` (1.0 = 0.05 m), `dax day daz` (axis-angle, 1.0 = 0.5 rad), `gripper`
  (-1 open, +1 close); 20 Hz control;
- a variation is the seed of robosuite's own generator (`env.rng`, shared by the placement
  sampler and the robot's initial-joint noise): variation `i` of split `s` seeds it with
  `SeedSequence([SPLIT_KEYS[s], i])`, written into the generator in place before a soft reset,
  so the same (task, split, index) gives the same initial state in any process, and the train,
  val (key 2) and test streams are disjoint seed streams;
- one hard reset right after `make` (it rebuilds the sim with the fast-render XML: no MSAA, no
  shadows, no reflections), then soft resets only (`hard_reset = False`);
- images come from robosuite's own offscreen renderer with `IMAGE_CONVENTION = "opencv"`, which
  is upright; no camera is rotated. robosuite never makes its GL context current before it
  renders, and a render context it drops frees its GL objects by id in whichever context is
  current, then releases the thread's context (see `free_render_context`): so the suite frees
  every render context itself, in its own GL context, and makes the env's context current before
  every reset and step;
- proprio (9-d, robomimic's low-dim choice) = eef position (3) + eef quaternion xyzw (4) +
  gripper joint positions (2); the object state never leaves the server;
- success = `env._check_success()`; the scripted experts (heetr_env.robosuite_experts) read the
  privileged sim state.
"""

from __future__ import annotations

import os
import re

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from . import EnvError, check_step  # noqa: E402

SUITE = "robosuite"
CONTROL_HZ = 20.0
MAX_STEPS = 700  # PLEX's cap for robosuite tasks; also the env horizon here
TASKS = [
    "Lift",
    "Stack",
    "Door",
    "PickPlaceCan",
    "PickPlaceMilk",
    "PickPlaceBread",
    "PickPlaceCereal",
    "NutAssemblySquare",
    "NutAssemblyRound",
]
CAMERAS = ["agentview", "robot0_eye_in_hand", "frontview", "birdview", "sideview"]
PROPRIO_NAMES = [
    "eef_x", "eef_y", "eef_z",
    "eef_qx", "eef_qy", "eef_qz", "eef_qw",
    "gripper_q0", "gripper_q1",
]
ACTION_NAMES = ["dx", "dy", "dz", "dax", "day", "daz", "gripper"]
SPLIT_KEYS = {"train": 0, "test": 1, "val": 2}
# Unchanged since before val existed (resume compares it): val's key 2 is in `split_key`.
SEED_SCHEME = "numpy SeedSequence([split_key, index]); split_key train=0 test=1"

_imported = {}


def _robosuite():
    """Import robosuite once, with the image convention set before any env exists."""
    if not _imported:
        import robosuite
        import robosuite.macros as macros
        from robosuite.controllers import load_composite_controller_config

        macros.IMAGE_CONVENTION = "opencv"  # upright images ("opengl" is upside down)
        _imported.update(suite=robosuite, macros=macros, ctrl=load_composite_controller_config)
    return _imported


def benchmarks() -> dict[str, list[str]]:
    return {"paper": list(TASKS), "all": list(TASKS)}


def versions() -> dict[str, str]:
    rs = _robosuite()["suite"]
    return {"robosuite": getattr(rs, "__version__", "1.5.2"), "mujoco": mujoco.__version__}


def canonical_task(task: str) -> str:
    for t in TASKS:
        if task.lower() == t.lower():
            return t
    raise EnvError("unknown_task", f"unknown robosuite task {task!r}; known tasks: {', '.join(TASKS)}")


_OFFSAMPLES = re.compile(r'offsamples="\d+"')


def fast_render_xml(xml: str) -> str:
    """No MSAA, no shadows, no reflections (sim-facts section 5): about 3x faster renders."""
    if "<quality" in xml:
        xml = re.sub(r"<quality([^>]*?)/>", lambda m: "<quality" + _OFFSAMPLES.sub("", m.group(1)) + ' offsamples="0"/>', xml)
    elif "<visual>" in xml:
        xml = xml.replace("<visual>", '<visual><quality offsamples="0"/>', 1)
    else:
        xml = re.sub(r"(<mujoco[^>]*>)", r'\1<visual><quality offsamples="0"/></visual>', xml, count=1)
    xml = re.sub(r'castshadow="[^"]*"', "", xml)
    xml = re.sub(r"<light(\s)", r'<light castshadow="false"\1', xml)
    xml = re.sub(r'(<material[^>]*?)\sreflectance="[^"]*"', r"\1", xml)
    xml = re.sub(r"<material(\s)", r'<material reflectance="0"\1', xml)
    return xml


def variation_seed(split: str, index: int) -> np.random.SeedSequence:
    if split not in SPLIT_KEYS:
        raise EnvError("bad_request", f"unknown split {split!r}; use 'train', 'val' or 'test'")
    return np.random.SeedSequence([SPLIT_KEYS[split], index])


def make_raw(task: str, cameras: list[str], height: int = 84, width: int = 84, horizon: int = MAX_STEPS, fast_render: bool = True):
    """A robosuite env as the suite uses it, already hard-reset once (with the fast XML)."""
    imp = _robosuite()
    ctrl = imp["ctrl"](controller="BASIC", robot="Panda")
    env = imp["suite"].make(
        task,
        robots="Panda",
        controller_configs=ctrl,
        has_renderer=False,
        has_offscreen_renderer=bool(cameras),
        use_camera_obs=bool(cameras),
        use_object_obs=True,
        camera_names=list(cameras) if cameras else "agentview",
        camera_heights=height,
        camera_widths=width,
        control_freq=int(CONTROL_HZ),
        horizon=horizon,
        ignore_done=True,
        reward_shaping=False,
        hard_reset=True,
        seed=0,
    )
    if fast_render and cameras:
        env.set_xml_processor(fast_render_xml)
    # The hard reset builds a new sim and render context but (renderer != "mujoco") never frees
    # the ones `make` built: they would wait in a reference cycle for Python's garbage collector,
    # whose __del__ then deletes the live context's framebuffer and textures. Free them now.
    free_render_context(render_context(env))
    env.reset()  # the one hard reset (applies the XML processor)
    env.hard_reset = False
    return env


def render_context(env):
    """robosuite's offscreen render context of `env` (None without cameras)."""
    sim = getattr(env, "sim", None)
    return getattr(sim, "_render_context_offscreen", None) if sim is not None else None


def free_render_context(rc) -> None:
    """Free a robosuite render context in its own GL context, once.

    robosuite leaves this to `MjRenderContext.__del__`, which runs `mjr_freeContext` (glDelete* of
    the context's framebuffer, renderbuffers and textures, by id) in whichever GL context is
    current at that moment, and then `eglReleaseThread`, which leaves no context current. Two envs
    of one model have the same ids, so dropping one env (the server's `make` replaces its env;
    the garbage collector finds the context a hard reset dropped) broke the other's renders into
    reads of uninitialised memory: different images in every run. Freed here first, `__del__`
    finds nothing left to free.
    """
    gl = getattr(rc, "gl_ctx", None) if rc is not None else None
    if gl is None or not getattr(gl, "_context", None):
        return
    gl.make_current()
    rc.con.free()
    gl.free()


def make_current(env) -> None:
    """Make `env`'s GL context current: robosuite renders into whichever context is current."""
    rc = render_context(env)
    if rc is not None:
        rc.gl_ctx.make_current()


def seeded_reset(env, split: str, index: int) -> dict:
    """Soft reset to variation `index` of `split`; returns robosuite's observation dict."""
    fresh = np.random.default_rng(variation_seed(split, index))
    env.rng.bit_generator.state = fresh.bit_generator.state  # in place: samplers hold env.rng
    make_current(env)
    return env.reset()


def close_raw(env) -> None:
    """Close an env of `make_raw`, its render context freed in its own GL context first."""
    free_render_context(render_context(env))
    env.close()


def proprio_of(obs: dict) -> np.ndarray:
    return np.concatenate([obs["robot0_eef_pos"], obs["robot0_eef_quat"], obs["robot0_gripper_qpos"]]).astype(np.float64)


class RobosuiteEnv:
    def __init__(self, task: str, cameras: list[str], height: int, width: int, max_steps: int, options: dict):
        self.task = canonical_task(task)
        for cam in cameras:
            if cam not in CAMERAS:
                raise EnvError("unknown_camera", f"robosuite has no camera {cam!r}; cameras: {', '.join(CAMERAS)}")
        if len(set(cameras)) != len(cameras):
            raise EnvError("bad_request", f"camera listed twice in {cameras}")
        if cameras and not (1 <= height <= 512 and 1 <= width <= 512):
            raise EnvError("bad_request", f"resolution {height}x{width} out of range (1..512 x 1..512)")
        if not 1 <= max_steps <= 10_000:
            raise EnvError("bad_request", f"max_steps {max_steps} out of range 1..10000")
        unknown = set(options) - {"fast_render"}
        if unknown:
            raise EnvError("bad_request", f"unknown robosuite options {sorted(unknown)}")
        from ..robosuite_experts import make_expert

        self.cameras = list(cameras)
        self.height, self.width = int(height), int(width)
        self.max_steps = int(max_steps)
        try:
            self.env = make_raw(self.task, self.cameras, self.height, self.width, max(self.max_steps, MAX_STEPS), options.get("fast_render", True))
        except EnvError:
            raise
        except Exception as exc:  # noqa: BLE001
            msg = str(exc)
            if self.cameras and ("GL" in msg or "EGL" in msg or "context" in msg.lower()):
                raise EnvError("gl_error", f"cannot render offscreen: {exc}") from exc
            raise
        self.expert = make_expert(self.task, self.env)
        self.obs = None
        self.t = 0

    def describe(self) -> dict:
        return {
            "suite": SUITE,
            "task": self.task,
            "control_hz": CONTROL_HZ,
            "max_steps": self.max_steps,
            "action_dim": 7,
            "action_low": [-1.0] * 7,
            "action_high": [1.0] * 7,
            "action_names": ACTION_NAMES,
            "proprio_names": PROPRIO_NAMES,
            "cameras": [{"name": c, "height": self.height, "width": self.width, "rotated_180": False} for c in self.cameras],
        }

    def _observation(self, reward: float, success: bool, truncated: bool, want_expert: bool):
        header = {"t": self.t, "reward": float(reward), "success": bool(success), "truncated": bool(truncated)}
        blobs = {}
        for cam in self.cameras:
            blobs[f"image/{cam}"] = np.ascontiguousarray(self.obs[f"{cam}_image"], dtype=np.uint8)
        blobs["proprio"] = proprio_of(self.obs)
        if want_expert:
            blobs["expert_action"] = self.expert.act(self.obs)
        return header, blobs

    def reset(self, split: str, variation: int, want_expert: bool):
        if not isinstance(variation, int) or variation < 0 or variation > 1_000_000:
            raise EnvError("bad_request", f"variation must be an integer in 0..1000000, got {variation!r}")
        self.obs = seeded_reset(self.env, split, variation)
        self.expert.reset(self.obs)
        self.t = 0
        header, blobs = self._observation(0.0, bool(self.env._check_success()), False, want_expert)
        header["variation_info"] = {
            "split": split,
            "index": variation,
            "seed_scheme": SEED_SCHEME,
            "split_key": str(SPLIT_KEYS[split]),
        }
        return header, blobs

    def step(self, action: np.ndarray, want_expert: bool):
        check_step(self.obs, self.t, self.max_steps, action, 7, "robosuite (Panda OSC_POSE)")
        a = np.clip(action, -1.0, 1.0).astype(np.float64)
        make_current(self.env)
        obs, reward, _done, _info = self.env.step(a)
        self.obs = obs
        self.t += 1
        truncated = self.t >= self.max_steps
        return self._observation(reward, bool(self.env._check_success()), truncated, want_expert)

    def expert_action(self) -> np.ndarray:
        if self.obs is None:
            raise EnvError("state_error", "expert before reset")
        return self.expert.act(self.obs)

    def close(self) -> None:
        try:
            close_raw(self.env)
        except Exception:  # noqa: BLE001
            pass


def make(task: str, cameras: list[str], height: int, width: int, max_steps: int, options: dict) -> RobosuiteEnv:
    return RobosuiteEnv(task, cameras, height, width, max_steps, options)
