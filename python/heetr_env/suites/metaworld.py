"""Meta-World 3.1.1 behind the HEETR env protocol.

Choices (docs/ENV_PROTOCOL.md, sim-facts.md section 3):
- a variation is one frozen `rand_vec` (the object/goal placement), selected with `set_task`;
  `reset(seed=...)` is ignored by Meta-World and never used;
- the variations of a task form three infinite, seeded sequences, splits "train", "test" and
  "val". The first 50 of train and test are exactly `metaworld.ML1(task, seed=0).train_tasks`
  and `.test_tasks` (benchmark seed 0, ML1's seed+1 for test); val is the same draw seeded 2;
  index 50 and on continue the same random stream, so a task can have more than 50 demos
  without reusing a placement;
- images are rendered with one `mujoco.Renderer` per env (several cameras), after the speed fix
  (no MSAA, no shadows, no reflections), optionally with the meshes simplified for the renderer
  (option `mesh_detail`, heetr_env.meshes: the physics is untouched), and turned upright: a camera whose image-up vector
  points down (all `corner*` cameras) is rotated 180 degrees, `img[::-1, ::-1]`;
- proprio (8-d, as PLEX) = hand xyz + gripper opening of the current and the previous step,
  `obs[0:4] ++ obs[18:22]`; the 39-d state never leaves the server.
"""

from __future__ import annotations

import json
import pickle

import mujoco
import numpy as np

import metaworld
from metaworld import env_dict

from ..experts import MetaWorldExpert
from ..meshes import simplify_faces
from . import EnvError, check_step

SUITE = "metaworld"
CONTROL_HZ = 80.0  # frame_skip 5 x timestep 0.0025 s
MAX_STEPS = 500  # Meta-World's max_path_length: step 500 truncates
CAMERAS = ["corner", "corner2", "corner3", "corner4", "topview", "behindGripper", "gripperPOV"]
PROPRIO_NAMES = [
    "hand_x", "hand_y", "hand_z", "gripper_open",
    "prev_hand_x", "prev_hand_y", "prev_hand_z", "prev_gripper_open",
]
ACTION_NAMES = ["dx", "dy", "dz", "gripper"]
BENCHMARK_SEED = 0
# train and test as ML1(name, seed); val is a third stream of the same draw (the seed after
# test's), so no choice made on val ever sees a test start (python/tests/test_splits.py).
SPLIT_SEEDS = {"train": BENCHMARK_SEED, "test": BENCHMARK_SEED + 1, "val": BENCHMARK_SEED + 2}


def benchmarks() -> dict[str, list[str]]:
    return {
        "ml45-train": list(env_dict.ML45_V3["train"].keys()),
        "ml45-test": list(env_dict.ML45_V3["test"].keys()),
        "ml10-train": list(env_dict.ML10_V3["train"].keys()),
        "ml10-test": list(env_dict.ML10_V3["test"].keys()),
        "all": list(env_dict.ALL_V3_ENVIRONMENTS.keys()),
    }


def versions() -> dict[str, str]:
    return {"metaworld": getattr(metaworld, "__version__", "3.1.1"), "mujoco": mujoco.__version__}


def canonical_task(task: str) -> str:
    name = task if task.endswith("-v3") else f"{task}-v3"
    if name not in env_dict.ALL_V3_ENVIRONMENTS:
        raise EnvError(
            "unknown_task",
            f"unknown Meta-World task {task!r}; known v3 tasks: {', '.join(sorted(env_dict.ALL_V3_ENVIRONMENTS))}",
        )
    return name


_VARIATION_CACHE: dict[tuple[str, str], list] = {}


def variation_tasks(task: str, split: str, count: int) -> list:
    """The first `count` (at least 50) variations of `task` in `split`, as Meta-World Tasks.

    Replays `metaworld._make_tasks` (same seeding, same env construction, same resets) for as
    many resets as needed, so the first 50 equal ML1(task, seed=0).{train,test}_tasks.
    """
    if split not in SPLIT_SEEDS:
        raise EnvError("bad_request", f"unknown split {split!r}; use 'train', 'val' or 'test'")
    key = (task, split)
    cached = _VARIATION_CACHE.get(key)
    if cached is not None and len(cached) >= count:
        return cached
    n = max(50, -(-count // 50) * 50)
    cls = env_dict.ALL_V3_ENVIRONMENTS[task]
    kwargs0 = dict(env_dict.ML1_ARGS_KWARGS[task]["kwargs"])
    del kwargs0["task_id"]
    state = np.random.get_state()
    np.random.seed(SPLIT_SEEDS[split])
    try:
        env = cls()
        env._freeze_rand_vec = False
        env._set_task_called = True
        env._set_task_inner(**kwargs0)
        rand_vecs = []
        for _ in range(n):
            env.reset()
            rand_vecs.append(env._last_rand_vec)
        env.close()
    finally:
        np.random.set_state(state)
    tasks = []
    for rv in rand_vecs:
        kw = dict(kwargs0)
        kw.update(dict(rand_vec=rv, env_cls=cls))
        kw.update(metaworld._ML_OVERRIDE)
        tasks.append(metaworld._encode_task(task, kw))
    _VARIATION_CACHE[key] = tasks
    return tasks


def apply_fast_render(model) -> None:
    """sim-facts section 2: 296 -> 14.5 ms/frame on llvmpipe, visually the same at 64-128 px."""
    model.vis.quality.offsamples = 0
    model.light_castshadow[:] = 0
    model.mat_reflectance[:] = 0


class MetaWorldEnv:
    def __init__(self, task: str, cameras: list[str], height: int, width: int, max_steps: int, options: dict):
        self.task = canonical_task(task)
        for cam in cameras:
            if cam not in CAMERAS:
                raise EnvError("unknown_camera", f"Meta-World has no camera {cam!r}; cameras: {', '.join(CAMERAS)}")
        if len(set(cameras)) != len(cameras):
            raise EnvError("bad_request", f"camera listed twice in {cameras}")
        if cameras and not (1 <= height <= 480 and 1 <= width <= 640):
            raise EnvError("bad_request", f"resolution {height}x{width} out of range (1..480 x 1..640)")
        if not 1 <= max_steps <= MAX_STEPS:
            raise EnvError("bad_request", f"max_steps {max_steps} out of range 1..{MAX_STEPS} (Meta-World's horizon)")
        unknown = set(options) - {"fast_render", "mesh_detail"}
        if unknown:
            raise EnvError("bad_request", f"unknown Meta-World options {sorted(unknown)}")
        detail = options.get("mesh_detail", 1.0)
        if isinstance(detail, bool) or not isinstance(detail, (int, float)) or not 0.0 < detail <= 1.0:
            raise EnvError("bad_request", f"mesh_detail must be a number in (0, 1] (1 = full meshes), got {detail!r}")
        self.cameras = list(cameras)
        self.height, self.width = int(height), int(width)
        self.max_steps = int(max_steps)
        self.env = env_dict.ALL_V3_ENVIRONMENTS[self.task]()
        self.env.max_path_length = MAX_STEPS
        if options.get("fast_render", True):
            apply_fast_render(self.env.model)
        self.mesh_detail = float(detail)
        self.mesh_faces = simplify_faces(self.env.model, self.mesh_detail) if self.cameras else None
        self.expert = MetaWorldExpert(self.task)
        self.renderer = None
        self.rotate: dict[str, bool] = {}
        self.obs = None
        self.t = 0
        self.variation = None
        self.split = None
        if self.cameras:
            try:
                self.renderer = mujoco.Renderer(self.env.model, height=self.height, width=self.width)
            except Exception as exc:  # noqa: BLE001 - any GL failure is reported as such
                raise EnvError("gl_error", f"cannot create an offscreen GL context: {exc}") from exc
            # Upright rule: a camera whose image-up axis (camera y, in world) points down renders
            # upside down; rotate it 180 degrees. Fixed per camera, decided at the init pose.
            mujoco.mj_forward(self.env.model, self.env.data)
            for cam in self.cameras:
                cid = self.env.model.camera(cam).id
                up = self.env.data.cam_xmat[cid].reshape(3, 3)[:, 1]
                self.rotate[cam] = bool(up[2] < -0.1)

    def describe(self) -> dict:
        return {
            "suite": SUITE,
            "task": self.task,
            "control_hz": CONTROL_HZ,
            "max_steps": self.max_steps,
            "action_dim": 4,
            "action_low": [-1.0] * 4,
            "action_high": [1.0] * 4,
            "action_names": ACTION_NAMES,
            "proprio_names": PROPRIO_NAMES,
            "cameras": [
                {"name": c, "height": self.height, "width": self.width, "rotated_180": self.rotate[c]} for c in self.cameras
            ],
            "mesh_detail": self.mesh_detail,
            "mesh_faces": list(self.mesh_faces) if self.mesh_faces else None,
        }

    def _images(self) -> dict[str, np.ndarray]:
        out = {}
        for cam in self.cameras:
            self.renderer.update_scene(self.env.data, camera=cam)
            img = self.renderer.render()
            if self.rotate[cam]:
                img = img[::-1, ::-1]
            out[f"image/{cam}"] = np.ascontiguousarray(img)
        return out

    def _observation(self, reward: float, success: bool, truncated: bool, want_expert: bool):
        header = {
            "t": self.t,
            "reward": float(reward),
            "success": bool(success),
            "truncated": bool(truncated),
        }
        blobs = self._images()
        o = self.obs
        blobs["proprio"] = np.concatenate([o[0:4], o[18:22]]).astype(np.float64)
        if want_expert:
            blobs["expert_action"] = self.expert.act(self.env, o)
        return header, blobs

    def reset(self, split: str, variation: int, want_expert: bool):
        if not isinstance(variation, int) or variation < 0 or variation > 1_000_000:
            raise EnvError("bad_request", f"variation must be an integer in 0..1000000, got {variation!r}")
        tasks = variation_tasks(self.task, split, variation + 1)
        self.env.set_task(tasks[variation])
        obs, _ = self.env.reset()
        self.obs = obs
        self.t = 0
        self.split, self.variation = split, variation
        header, blobs = self._observation(0.0, False, False, want_expert)
        rv = pickle.loads(tasks[variation].data)["rand_vec"]
        header["variation_info"] = {
            "split": split,
            "index": variation,
            "benchmark_seed": BENCHMARK_SEED,
            "rand_vec": json.dumps([float(x) for x in rv]),
        }
        return header, blobs

    def step(self, action: np.ndarray, want_expert: bool):
        check_step(self.obs, self.t, self.max_steps, action, 4, "Meta-World")
        a = np.clip(action, -1.0, 1.0).astype(np.float32)
        obs, reward, _terminated, truncated, info = self.env.step(a)
        self.obs = obs
        self.t += 1
        truncated = bool(truncated) or self.t >= self.max_steps
        return self._observation(reward, info["success"] > 0.5, truncated, want_expert)

    def expert_action(self) -> np.ndarray:
        if self.obs is None:
            raise EnvError("state_error", "expert before reset")
        return self.expert.act(self.env, self.obs)

    def close(self) -> None:
        if self.renderer is not None:
            self.renderer.close()
            self.renderer = None
        self.env.close()


def make(task: str, cameras: list[str], height: int, width: int, max_steps: int, options: dict) -> MetaWorldEnv:
    return MetaWorldEnv(task, cameras, height, width, max_steps, options)
