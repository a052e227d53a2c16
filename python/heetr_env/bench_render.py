"""What simplified meshes (`mesh_detail`) buy: the render time of one frame, full meshes against
each detail, on the same scenes, and how far the frames move.

    python -m heetr_env.bench_render --tasks door-lock,bin-picking --details 0.25,0.1 --frames 100

For each task, two envs from the same start step the scripted expert side by side; at every
step each env renders its frame and the times alternate between them (so both see the same
machine). One JSON line per (task, detail): median ms per frame of each, their ratio, the
face counts, the frames' mean absolute difference and the share of pixels more than 16 grey
levels apart, and whether the physics stayed bit for bit the same.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
import warnings


def frame_ms(env) -> float:
    t0 = time.perf_counter()
    env._images()
    return 1e3 * (time.perf_counter() - t0)


def compare(task: str, detail: float, frames: int, resolution: int) -> dict:
    import numpy as np

    from .suites.metaworld import MetaWorldEnv

    full = MetaWorldEnv(task, ["corner"], resolution, resolution, 500, {})
    low = MetaWorldEnv(task, ["corner"], resolution, resolution, 500, {"mesh_detail": detail})
    try:
        ha, a = full.reset("test", 0, True)
        hb, b = low.reset("test", 0, True)
        t_full, t_low, diffs, far, same = [], [], [], [], True
        for _ in range(frames):
            t_full.append(frame_ms(full))
            t_low.append(frame_ms(low))
            d = np.abs(a["image/corner"].astype(int) - b["image/corner"])
            diffs.append(d.mean())
            far.append((d.max(-1) > 16).mean())
            act = a["expert_action"]
            ha, a = full.step(act, True)
            hb, b = low.step(act, True)
            same &= a["proprio"].tobytes() == b["proprio"].tobytes() and ha["reward"] == hb["reward"]
            if ha["truncated"]:
                break
        mf, ml = statistics.median(t_full), statistics.median(t_low)
        return {
            "task": full.task,
            "mesh_detail": detail,
            "frames": len(t_full),
            "faces": list(low.mesh_faces),
            "full_ms": round(mf, 2),
            "simplified_ms": round(ml, 2),
            "speedup": round(mf / ml, 2),
            "mean_abs_diff": round(float(np.mean(diffs)), 3),
            "pixels_over_16": round(float(np.mean(far)), 4),
            "physics_identical": bool(same),
            "load": os.getloadavg()[0],
        }
    finally:
        full.close()
        low.close()


def main() -> None:
    os.environ.setdefault("MUJOCO_GL", "egl")
    warnings.filterwarnings("ignore", category=UserWarning)
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--tasks", default="door-lock,door-unlock,hand-insert,bin-picking,box-close")
    ap.add_argument("--details", default="0.25,0.1")
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--resolution", type=int, default=84)
    a = ap.parse_args()
    for task in [t for t in a.tasks.split(",") if t]:
        for detail in [float(d) for d in a.details.split(",") if d]:
            print(json.dumps(compare(task, detail, a.frames, a.resolution)), flush=True)


if __name__ == "__main__":
    main()
