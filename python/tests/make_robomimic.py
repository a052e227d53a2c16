"""Write a small robomimic-layout HDF5 file with distinctive values (tests and the import benchmark).

    python python/tests/make_robomimic.py OUT.hdf5                      # the test file: demo_0, demo_2, demo_10
    python python/tests/make_robomimic.py OUT.hdf5 --variant nan_actions
    python python/tests/make_robomimic.py OUT.hdf5 --demos 50 --steps 150 --size 84 [--noise]   # benchmark size

Values are formulas of (demo number, step, ...) that the Rust test (crates/heetr-cli/tests/import.rs)
recomputes, so it can check pixels and floats bit for bit without reading HDF5 itself:
  pixel(cam, d, t, y, x, c) = (cam * 50 + d * 7 + t * 3 + y * 5 + x * 11 + c * 17) % 256   (row y = 0 is the top)
  proprio(d, t, j)         = 1000 + d * 100 + t + j / 8         (j: eef_pos 0..3, eef_quat 3..7, gripper_qpos 7..9)
  action(d, t, j)          = (d * 8 + t * 2 + j) % 256 / 256 - 0.5    (in [-0.5, 0.5); both exact in float32)
Rewards are sparse: demo 0 succeeds on its last transition, demo 2 at transition steps - 3, others never.
"""

from __future__ import annotations

import argparse
import json

import h5py
import numpy as np

CAMERAS = ("agentview", "robot0_eye_in_hand")
VARIANTS = (
    "good",
    "no_obs",  # raw robosuite demo.hdf5: states + actions + model_file, no obs/
    "no_data",  # HDF5 without /data
    "no_demos",  # /data without demo_<i>
    "image_dtype",  # agentview_image stored as float32
    "image_shape",  # agentview_image without the channel axis
    "actions_rank",  # actions stored as (N,)
    "nan_actions",  # a NaN in demo_2's actions
    "no_gripper",  # robot0_gripper_qpos missing: proprio absent
)


def pixels(cam: int, d: int, n: int, h: int, w: int) -> np.ndarray:
    t = np.arange(n).reshape(n, 1, 1, 1)
    y = np.arange(h).reshape(1, h, 1, 1)
    x = np.arange(w).reshape(1, 1, w, 1)
    c = np.arange(3).reshape(1, 1, 1, 3)
    return ((cam * 50 + d * 7 + t * 3 + y * 5 + x * 11 + c * 17) % 256).astype(np.uint8)


def proprio(d: int, n: int) -> np.ndarray:
    t = np.arange(n, dtype=np.float64).reshape(n, 1)
    j = np.arange(9, dtype=np.float64).reshape(1, 9)
    return 1000 + d * 100 + t + j / 8


def actions(d: int, n: int) -> np.ndarray:
    t = np.arange(n, dtype=np.float64).reshape(n, 1)
    j = np.arange(7, dtype=np.float64).reshape(1, 7)
    return (d * 8 + t * 2 + j) % 256 / 256 - 0.5


def steps_of(d: int, steps: int | None) -> int:
    return steps if steps is not None else 5 + d % 7  # demo_0: 5, demo_2: 7, demo_10: 8


def write(
    path: str, variant: str = "good", demos=(0, 2, 10), steps: int | None = None, size: int = 8, noise: bool = False
) -> None:
    """`noise`: uniform random pixels instead of the formula (incompressible: the benchmark's
    worst case; rendered frames compress between the two)."""
    rng = np.random.default_rng(0)
    if variant not in VARIANTS:
        raise ValueError(f"unknown variant {variant!r}; one of {VARIANTS}")
    with h5py.File(path, "w") as f:
        if variant == "no_data":
            f.create_dataset("observations", data=np.zeros((3, 4)))
            return
        data = f.create_group("data")
        env_args = {
            "env_name": "Lift",
            "env_type": 1,
            "env_version": "1.4.1",
            "env_kwargs": {
                "control_freq": 20,
                "reward_shaping": False,
                "controller_configs": {"type": "OSC_POSE"},
                "camera_names": list(CAMERAS),
            },
        }
        if variant == "no_obs":
            data.attrs["env"] = "Lift"  # robosuite's raw collect_human_demonstrations layout
        else:
            data.attrs["env_args"] = json.dumps(env_args)
        if variant == "no_demos":
            data.create_group("trajectory_0")
            return
        total = 0
        for d in demos:
            n = steps_of(d, steps)
            total += n
            g = data.create_group(f"demo_{d}")
            g.attrs["num_samples"] = n
            g.attrs["model_file"] = "<mujoco/>"
            g.create_dataset("states", data=np.zeros((n, 32)))
            act = actions(d, n)
            if variant == "actions_rank":
                act = act[:, 0]
            if variant == "nan_actions" and d == 2:
                act[3, 4] = np.nan
            g.create_dataset("actions", data=act)
            if variant == "no_obs":
                continue
            rewards = np.zeros(n)
            if d == 0:
                rewards[n - 1] = 1.0
            elif d == 2:
                rewards[n - 3 :] = 1.0
            g.create_dataset("rewards", data=rewards)
            dones = np.zeros(n, dtype=np.int64)
            dones[-1] = 1
            g.create_dataset("dones", data=dones)
            for group, shift in (("obs", 0), ("next_obs", 1)):
                o = g.create_group(group)
                for ci, cam in enumerate(CAMERAS):
                    img = pixels(ci, d, n + 1, size, size)[shift : shift + n]
                    if noise:
                        img = rng.integers(0, 256, img.shape, dtype=np.uint8)
                    if variant == "image_dtype" and ci == 0:
                        img = img.astype(np.float32) / 255.0
                    if variant == "image_shape" and ci == 0:
                        img = img[..., 0]
                    # one camera gzip-compressed, as dataset_states_to_obs.py --compress writes it
                    o.create_dataset(f"{cam}_image", data=img, compression="gzip" if ci == 1 else None)
                prop = proprio(d, n + 1)[shift : shift + n]
                o.create_dataset("robot0_eef_pos", data=prop[:, 0:3])
                o.create_dataset("robot0_eef_quat", data=prop[:, 3:7].astype(np.float32))
                if variant != "no_gripper":
                    o.create_dataset("robot0_gripper_qpos", data=prop[:, 7:9])
                o.create_dataset("object", data=np.full((n, 10), 0.5))
                o.create_dataset("robot0_joint_pos", data=np.zeros((n, 7)))
        data.attrs["total"] = total
        names = [f"demo_{d}" for d in demos]
        mask = f.create_group("mask")
        # unsorted and as bytes, as robomimic's split_train_val.py writes them
        mask.create_dataset("train", data=np.array([n.encode() for n in reversed(names[::2])], dtype="S"))
        mask.create_dataset("valid", data=np.array([n.encode() for n in names[1::2]], dtype="S"))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("out")
    p.add_argument("--variant", default="good", choices=VARIANTS)
    p.add_argument("--demos", type=int, help="demo_0 .. demo_{N-1} instead of demo_0, demo_2, demo_10")
    p.add_argument("--steps", type=int, help="steps per demo (default 5 + d %% 7)")
    p.add_argument("--size", type=int, default=8, help="square image size")
    p.add_argument("--noise", action="store_true", help="random pixels (incompressible) instead of the formula")
    a = p.parse_args()
    demos = tuple(range(a.demos)) if a.demos else (0, 2, 10)
    write(a.out, a.variant, demos, a.steps, a.size, a.noise)


if __name__ == "__main__":
    main()
