"""Read a LeRobot dataset back with LeRobot's own loader and dump what it returns (run with the
interpreter of the venv that has lerobot, .venv-lerobot; tests of `heetr export lerobot`).

    .venv-lerobot/bin/python python/tests/read_lerobot.py DIR OUT.npz
    .venv-lerobot/bin/python python/tests/read_lerobot.py DIR OUTDIR --raw

OUT.npz holds, in LeRobotDataset's item order: `episode_index`, `frame_index`, `task_index`,
`timestamp`, `observation.state` and `action` (when the dataset has them), and per camera key
`observation.images.<cam>` as uint8 [N, H, W, 3] (LeRobot returns float [3, H, W] in [0, 1]);
`tasks` the task string of every item, `meta` a JSON string with fps, total_episodes,
total_frames, camera keys and codebase_version. With --raw, OUTDIR gets each array as
`<key>.bin` (little-endian: int64, float32, uint8) and `meta.json` (the meta above plus `tasks`
and every array's dtype and shape), for readers without numpy (the Rust CLI test).
"""

from __future__ import annotations

import json
import sys

import numpy as np


def main() -> int:
    root, out = sys.argv[1], sys.argv[2]
    raw = "--raw" in sys.argv[3:]
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset("heetr/export", root=root, video_backend="pyav")
    keys = ds.meta.camera_keys
    cols: dict[str, list] = {}
    tasks = []
    for i in range(len(ds)):
        item = ds[i]
        for k in ("episode_index", "frame_index", "task_index", "timestamp", "observation.state", "action"):
            if k in item:
                cols.setdefault(k, []).append(item[k].numpy())
        for k in keys:
            img = item[k].numpy()  # [3, H, W] float in [0, 1]
            cols.setdefault(k, []).append(np.round(np.transpose(img, (1, 2, 0)) * 255).astype(np.uint8))
        tasks.append(item["task"])
    arrays = {k: np.stack(v) for k, v in cols.items()}
    meta = {
        "fps": ds.meta.fps,
        "total_episodes": ds.meta.total_episodes,
        "total_frames": ds.meta.total_frames,
        "camera_keys": list(keys),
        "codebase_version": ds.meta.info["codebase_version"],
        "features": {k: v.get("names") for k, v in ds.meta.features.items()},
    }
    if raw:
        import os

        os.makedirs(out, exist_ok=True)
        meta["tasks"] = tasks
        meta["arrays"] = {}
        for k, v in arrays.items():
            v = v.astype(np.float32) if v.dtype.kind == "f" else v.astype(np.int64) if v.dtype.kind in "iu" and v.dtype != np.uint8 else v
            v = np.ascontiguousarray(v).astype(v.dtype.newbyteorder("<"))
            v.tofile(os.path.join(out, f"{k}.bin"))
            meta["arrays"][k] = {"dtype": str(v.dtype), "shape": list(v.shape)}
        with open(os.path.join(out, "meta.json"), "w") as f:
            json.dump(meta, f)
        return 0
    np.savez(out, tasks=np.array(tasks), meta=np.array(json.dumps(meta)), **arrays)
    return 0


if __name__ == "__main__":
    sys.exit(main())
