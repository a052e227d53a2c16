"""Pure-Python baseline for `heetr collect metaworld`: the same envs, variations, expert calls,
rendering and stopping rule, in one process, with no protocol and no episode writing.

    python -m heetr_env.bench --tasks door-lock,door-unlock --episodes 4 --resolution 84

Prints one line: `python-loop: N steps in S s (R steps/s)`, timed like the collector's summary
(from env construction to the last step).
"""

from __future__ import annotations

import argparse
import os
import time
import warnings


def main() -> None:
    os.environ.setdefault("MUJOCO_GL", "egl")
    warnings.filterwarnings("ignore", category=UserWarning)
    from .suites.metaworld import MetaWorldEnv

    ap = argparse.ArgumentParser()
    ap.add_argument("--tasks", required=True)
    ap.add_argument("--episodes", type=int, default=4)
    ap.add_argument("--resolution", type=int, default=84)
    ap.add_argument("--camera", default="corner")
    ap.add_argument("--max-steps", type=int, default=500)
    ap.add_argument("--success-hold", type=int, default=10)
    a = ap.parse_args()
    cams = [c for c in a.camera.split(",") if c]
    steps = 0
    t0 = time.perf_counter()
    for task in [t.strip() for t in a.tasks.split(",") if t.strip()]:
        env = MetaWorldEnv(task, cams, a.resolution, a.resolution, a.max_steps, {})
        for ep in range(a.episodes):
            header, blobs = env.reset("train", ep, True)
            consecutive = 0
            while True:
                action = blobs["expert_action"]
                consecutive = consecutive + 1 if header["success"] else 0
                if consecutive >= max(a.success_hold, 1) or header["truncated"] or header["t"] >= a.max_steps:
                    break
                header, blobs = env.step(action.astype("f4").astype("f8"), True)
                steps += 1
        env.close()
    dt = time.perf_counter() - t0
    print(f"python-loop: {steps} steps in {dt:.1f} s ({steps / dt:.1f} steps/s)", flush=True)


if __name__ == "__main__":
    main()
