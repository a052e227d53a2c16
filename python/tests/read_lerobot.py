"""Read a LeRobot dataset back with LeRobot's own loader and dump what it returns (run with the
interpreter of the venv that has lerobot, .venv-lerobot; tests of `heetr export lerobot`).

    .venv-lerobot/bin/python python/tests/read_lerobot.py DIR OUT.npz

OUT.npz holds, in LeRobotDataset's item order: `episode_index`, `frame_index`, `task_index`,
`timestamp`, `observation.state` and `action` (when the dataset has them), and per camera key
`observation.images.<cam>` as uint8 [N, H, W, 3] (LeRobot returns float [3, H, W] in [0, 1]);
`tasks` the task string of every item, `meta` a JSON string with fps, total_episodes,
total_frames, camera keys and codebase_version.
"""

from __future__ import annotations

import json
import sys

import numpy as np


def main() -> int:
    root, out = sys.argv[1], sys.argv[2]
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
    np.savez(out, tasks=np.array(tasks), meta=np.array(json.dumps(meta)), **arrays)
    return 0


if __name__ == "__main__":
    sys.exit(main())
