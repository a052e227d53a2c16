"""The LeRobot v3.0 writer (heetr_env.lerobot_export): the layout and column names against a
dataset LeRobot's own writer made (data/fixtures/lerobot/v30), and LeRobot's own loader
(`LeRobotDataset(repo_id, root=DIR)`, in .venv-lerobot: scripts/setup_lerobot.sh) reading the
export back with frames, state, actions and tasks matching.
Run: .venv/bin/python -m pytest python/tests/test_lerobot_export.py"""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

pa = pytest.importorskip("pyarrow")
pytest.importorskip("av")
import pyarrow.parquet as pq  # noqa: E402

from heetr_env.lerobot_export import Writer  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(os.path.dirname(HERE))
FIXTURE = os.path.join(REPO, "data", "fixtures", "lerobot", "v30")
LEROBOT_PY = os.path.join(REPO, ".venv-lerobot", "bin", "python")


def lerobot_python():
    """The interpreter that has lerobot, or skip saying why."""
    if not os.path.exists(LEROBOT_PY):
        pytest.skip(f"{LEROBOT_PY} missing: run scripts/setup_lerobot.sh v30 for LeRobot's loader")
    r = subprocess.run([LEROBOT_PY, "-c", "import lerobot.datasets.lerobot_dataset"], capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"lerobot is not importable in {LEROBOT_PY}: {r.stderr.strip().splitlines()[-1:]}")
    return LEROBOT_PY


def frames(e, n, h=32, w=32):
    """Smooth frames (video codecs keep them close): a gradient moving with the step."""
    y = np.arange(h).reshape(1, h, 1, 1)
    x = np.arange(w).reshape(1, 1, w, 1)
    t = np.arange(n).reshape(n, 1, 1, 1)
    c = np.arange(3).reshape(1, 1, 1, 3)
    return np.broadcast_to(20 + 2 * y + x + 4 * t + 25 * c + 15 * e, (n, h, w, 3)).astype(np.uint8)  # max 217


EPISODES = [("open the drawer", 7), ("close the drawer", 5), ("open the drawer", 4)]


def write(root, codec="av1"):
    w = Writer()
    w.create(root, 10, "heetr", codec, 30, [{"name": "corner", "height": 32, "width": 32}], ["q0", "q1"], ["dx", "dy", "g"])
    truth = []
    for e, (task, n) in enumerate(EPISODES):
        w.episode(e, task, n)
        img = frames(e, n)
        st = (np.arange(n * 2).reshape(n, 2) / 4 + 100 * e).astype(np.float32)
        ac = (np.arange(n * 3).reshape(n, 3) / 8 - e).astype(np.float32)
        for a in range(0, n, 3):  # chunks of 3 frames
            w.frames({"image/corner": img[a : a + 3], "state": st[a : a + 3], "action": ac[a : a + 3]})
        w.end_episode()
        truth.append((task, img, st, ac))
    w.finish()
    return truth


def test_layout_and_columns_match_lerobots_own_writer(tmp_path):
    root = str(tmp_path / "ds")
    write(root)
    for p in ("meta/info.json", "meta/stats.json", "meta/tasks.parquet", "meta/episodes/chunk-000/file-000.parquet",
              "data/chunk-000/file-000.parquet", "videos/observation.images.corner/chunk-000/file-000.mp4"):
        assert os.path.isfile(os.path.join(root, p)), p
    info = json.load(open(os.path.join(root, "meta/info.json")))
    ref = json.load(open(os.path.join(FIXTURE, "meta/info.json")))
    assert set(info) == set(ref)
    assert info["codebase_version"] == "v3.0" and info["total_episodes"] == 3 and info["total_frames"] == 16
    assert info["total_tasks"] == 2 and info["fps"] == 10 and info["splits"] == {"train": "0:3"}
    assert info["data_path"] == ref["data_path"] and info["video_path"] == ref["video_path"]
    cam = info["features"]["observation.images.corner"]
    assert set(cam["info"]) == set(ref["features"]["observation.images.front"]["info"])
    assert info["features"]["observation.state"] == {"dtype": "float32", "shape": [2], "names": ["q0", "q1"]}

    # data columns and types as LeRobot's (its fixture also has next.reward, which HEETR has not)
    data = pq.read_table(os.path.join(root, "data/chunk-000/file-000.parquet"))
    ref_data = pq.read_table(os.path.join(FIXTURE, "data/chunk-000/file-000.parquet"))
    for name in data.schema.names:
        assert str(data.schema.field(name).type).split("[")[0] == str(ref_data.schema.field(name).type).split("[")[0], name
    assert set(ref_data.schema.names) - set(data.schema.names) == {"next.reward"}

    eps = pq.read_table(os.path.join(root, "meta/episodes/chunk-000/file-000.parquet"))
    ref_eps = pq.read_table(os.path.join(FIXTURE, "meta/episodes/chunk-000/file-000.parquet"))
    ours = {n.replace("observation.images.corner", "CAM") for n in eps.schema.names}
    theirs = {n.replace("observation.images.front", "CAM") for n in ref_eps.schema.names
              if "observation.images.wrist" not in n and "next.reward" not in n}
    assert ours == theirs
    rows = eps.to_pylist()
    assert [(r["dataset_from_index"], r["dataset_to_index"]) for r in rows] == [(0, 7), (7, 12), (12, 16)]
    assert [r["videos/observation.images.corner/from_timestamp"] for r in rows] == [0.0, 0.7, 1.2]
    assert rows[1]["tasks"] == ["close the drawer"] and rows[1]["stats/action/count"] == [5]
    tasks = pq.read_table(os.path.join(root, "meta/tasks.parquet"))
    assert tasks.column("__index_level_0__").to_pylist() == ["open the drawer", "close the drawer"]
    stats = json.load(open(os.path.join(root, "meta/stats.json")))
    assert stats["observation.state"]["count"] == [16] and len(stats["observation.images.corner"]["mean"]) == 3


@pytest.mark.parametrize("codec", ["av1", "h264"])
def test_lerobots_loader_reads_the_export_back(tmp_path, codec):
    py = lerobot_python()
    root = str(tmp_path / "ds")
    truth = write(root, codec)
    out = str(tmp_path / "back.npz")
    r = subprocess.run([py, os.path.join(HERE, "read_lerobot.py"), root, out], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-3000:]
    z = np.load(out)
    meta = json.loads(str(z["meta"]))
    assert meta["codebase_version"] == "v3.0" and meta["total_frames"] == 16 and meta["fps"] == 10
    assert meta["features"]["action"] == ["dx", "dy", "g"]
    i = 0
    for e, (task, img, st, ac) in enumerate(truth):
        n = len(st)
        sl = slice(i, i + n)
        assert (z["episode_index"][sl] == e).all() and z["frame_index"][sl].tolist() == list(range(n))
        assert list(z["tasks"][sl]) == [task] * n
        np.testing.assert_array_equal(z["observation.state"][sl], st)
        np.testing.assert_array_equal(z["action"][sl], ac)
        got = z["observation.images.corner"][sl].astype(int)
        diff = np.abs(got - img.astype(int))
        # lossy video (yuv420p, crf 30): the same frames, each closest to its own source frame
        assert diff.mean() < 6, (codec, e, diff.mean())
        for k in range(n):
            errs = [np.abs(got[k] - img[j].astype(int)).mean() for j in range(n)]
            assert int(np.argmin(errs)) == k, (codec, e, k, errs)
        i += n
