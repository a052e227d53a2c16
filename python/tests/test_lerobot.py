"""The LeRobot reader (heetr_env.lerobot) on datasets LeRobot itself wrote
(data/fixtures/lerobot/, made by its make.py: v3.0 with lerobot 0.4.4 in AV1, H.264 and HEVC,
v2.1 with lerobot 0.3.3; v30-image and v21-image with a `dtype: image` camera, PNG bytes in the
parquet rows): mapping, tasks, frames, state and action values, and the errors for incomplete
datasets and mappings naming absent fields.
Run: .venv/bin/python -m pytest python/tests/test_lerobot.py"""

import os
import shutil
import sys

import numpy as np
import pytest

pytest.importorskip("av")
pytest.importorskip("pyarrow")

from heetr_env.client import Client, ServerError  # noqa: E402
from heetr_env.lerobot import Dataset  # noqa: E402
from heetr_env.suites import EnvError  # noqa: E402

FIX = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "data", "fixtures", "lerobot")
sys.path.insert(0, FIX)
import make as fixture  # noqa: E402  (data/fixtures/lerobot/make.py: the formulas)


def fx(name):
    path = os.path.join(FIX, name)
    if not os.path.isdir(path):
        pytest.fail(f"fixture {path} is missing: run data/fixtures/lerobot/make.py (see its README)")
    return path


def halves(frames):
    """(left, right) mean levels of each frame: step and episode (make.py's `image`)."""
    return [(round(float(f[:, 2:14].mean())), round(float(f[:, 18:30].mean()))) for f in frames]


def close(levels, e, steps):
    want = [(fixture.image(e, t)[0, 0, 0], fixture.image(e, t)[0, -1, 0]) for t in range(steps)]
    return all(abs(a - c) <= 4 and abs(b - d) <= 4 for (a, b), (c, d) in zip(levels, want)) and len(levels) == steps


def read_all(d, e):
    d.start(e)
    out = {}
    while True:
        h, b = d.next(4)  # small chunks: positions carry over between calls
        for k, v in b.items():
            out.setdefault(k, []).append(v)
        if h["done"]:
            return {k: np.concatenate(v) for k, v in out.items()}


@pytest.mark.parametrize("name,codec", [("v30", "libdav1d"), ("v30-h264", "h264"), ("v30-hevc", "hevc")])
def test_v30_maps_cameras_state_action_and_tasks(name, codec):
    d = Dataset(fx(name))
    o = d.open(32, 32)
    assert o["version"] == "v3.0" and o["fps"] == 10.0
    assert [c["name"] for c in o["cameras"]] == ["front", "wrist"]
    assert o["proprio_names"] == ["x", "y", "z", "roll", "pitch", "gripper"]
    assert o["action_names"] == ["dx", "dy", "dz", "gripper"]
    assert [(e["index"], e["steps"], e["task"]) for e in o["episodes"]] == [
        (0, 10, "open the drawer"), (1, 8, "push the block, then stop"), (2, 12, "open the drawer")]
    assert any(x.startswith("next.reward") for x in o["dropped"])
    for e, steps in [(1, 8), (0, 10), (2, 12)]:  # out of order: episodes seek into shared files
        b = read_all(d, e)
        for cam in ("front", "wrist"):
            assert b[f"image/{cam}"].shape == (steps, 32, 32, 3)
            assert close(halves(b[f"image/{cam}"]), e, steps), (name, e, halves(b[f"image/{cam}"]))
        # float32 in the parquet, exact through f64
        assert np.array_equal(b["proprio"], np.stack([fixture.state(e, t) for t in range(steps)]).astype(np.float64))
        assert np.array_equal(b["action"], np.stack([fixture.action(e, t) for t in range(steps)]).astype(np.float64))
    import av

    c = av.open(os.path.join(fx(name), "videos/observation.images.front/chunk-000/file-000.mp4"))
    assert c.streams.video[0].codec_context.name == codec
    c.close()


def test_v21_has_no_action_and_resizes():
    d = Dataset(fx("v21"))
    o = d.open(24, 40)
    assert o["version"] == "v2.1"
    assert o["action_names"] is None and o["proprio_names"] == ["j0", "j1", "j2", "j3", "j4", "j5"]
    assert any("no action feature" in x for x in o["dropped"])
    assert [(e["steps"], e["task"]) for e in o["episodes"]] == [(10, "wave"), (9, "wave"), (11, "wave")]
    b = read_all(d, 2)
    assert b["image/front"].shape == (11, 24, 40, 3) and "action" not in b
    # 32x32 covering 24x40 is 40x40, cut to the centre 24 rows: the halves stay left and right
    lv = [(round(float(f[:, 3:17].mean())), round(float(f[:, 23:37].mean()))) for f in b["image/front"]]
    assert close(lv, 2, 11), lv


@pytest.mark.parametrize("name,version", [("v30-image", "v3.0"), ("v21-image", "v2.1")])
def test_image_features_are_cameras(name, version):
    # LeRobot's writer embeds dtype image frames as PNG bytes in the parquet rows (no video file)
    d = Dataset(fx(name))
    o = d.open(32, 32)
    assert o["version"] == version
    assert [(c["name"], c["key"]) for c in o["cameras"]] == [
        ("front", "observation.images.front"), ("wrist", "observation.images.wrist")]
    assert o["mapped"][0].startswith("observation.images.front (image: encoded frames in the parquet rows, 32x32)")
    assert not any("observation.images" in x for x in o["dropped"]), o["dropped"]
    assert o["versions"]["pillow"]
    for e, steps in [(1, 5), (0, 6)]:
        b = read_all(d, e)
        # PNG is lossless: the image camera's frames are make.py's exactly; the video's within 4
        assert np.array_equal(b["image/front"], np.stack([fixture.image(e, t) for t in range(steps)]))
        assert close(halves(b["image/wrist"]), e, steps)
        assert np.array_equal(b["action"], np.stack([fixture.action(e, t) for t in range(steps)]).astype(np.float64))
    # resized by the rule of the videos (cover + centre crop): 32x32 covering 24x40 is 40x40
    b = Dataset(fx(name))
    b.open(24, 40, cameras=["front"])
    f = read_all(b, 0)["image/front"]
    assert f.shape == (6, 24, 40, 3)
    lv = [(round(float(x[:, 3:17].mean())), round(float(x[:, 23:37].mean()))) for x in f]
    assert close(lv, 0, 6), lv


def test_image_cells_as_jpeg_or_a_path_and_bad_bytes(tmp_path):
    import io

    import pyarrow as pa
    import pyarrow.parquet as pq
    from PIL import Image

    root = copy(tmp_path, "v30-image")
    data = os.path.join(root, "data/chunk-000/file-000.parquet")
    t = pq.read_table(data)
    key = "observation.images.front"
    cells = t.column(key).to_pylist()
    # JPEG bytes (datasets converted from other formats hold them); row 2 as a file by path
    jpeg = []
    for i, c in enumerate(cells):
        im = Image.open(io.BytesIO(c["bytes"]))
        buf = io.BytesIO()
        im.save(buf, format="JPEG", quality=95)
        jpeg.append({"bytes": buf.getvalue(), "path": c["path"]})
    im = Image.open(io.BytesIO(cells[2]["bytes"]))
    im.save(os.path.join(root, "frame2.png"))
    jpeg[2] = {"bytes": None, "path": "frame2.png"}

    def write(cells):
        col = pa.array(cells, type=t.schema.field(key).type)
        pq.write_table(t.set_column(t.column_names.index(key), key, col), data)

    write(jpeg)
    d = Dataset(root)
    d.open(32, 32, cameras=["front"])
    f = read_all(d, 0)["image/front"]
    want = np.stack([fixture.image(0, t) for t in range(6)]).astype(int)
    assert np.abs(f.astype(int) - want).max() <= 8  # JPEG at quality 95 on flat halves
    assert np.array_equal(f[2], fixture.image(0, 2))  # the PNG file, lossless
    # a cell that is not an image, and one with neither bytes nor a file: the file, episode,
    # column and frame are named
    bad = list(jpeg)
    bad[1] = {"bytes": b"not an image", "path": None}
    write(bad)
    d = Dataset(root)
    d.open(32, 32, cameras=["front"])
    with pytest.raises(EnvError) as e:
        read_all(d, 0)
    assert e.value.kind == "bad_field"
    assert "file-000.parquet episode 0 column observation.images.front frame 1: not a readable image" in e.value.message
    bad[1] = {"bytes": None, "path": "gone.png"}
    write(bad)
    d = Dataset(root)
    d.open(32, 32, cameras=["front"])
    with pytest.raises(EnvError) as e:
        read_all(d, 0)
    assert e.value.kind == "missing_file" and "frame 1: no image bytes in the row and no file" in e.value.message


def copy(tmp_path, name="v30"):
    dst = tmp_path / name
    shutil.copytree(fx(name), dst)
    return str(dst)


def test_missing_files_and_fields_name_the_file_and_the_fix(tmp_path):
    root = copy(tmp_path)
    os.remove(os.path.join(root, "videos/observation.images.wrist/chunk-000/file-000.mp4"))
    with pytest.raises(EnvError) as e:
        Dataset(root).open(32, 32)
    assert e.value.kind == "missing_file"
    assert "observation.images.wrist/chunk-000/file-000.mp4: missing (episode 0's observation.images.wrist video)" in e.value.message
    assert "download the dataset again" in e.value.message
    # the camera left out: the rest imports
    assert [c["name"] for c in Dataset(root).open(32, 32, cameras=["front"])["cameras"]] == ["front"]
    os.remove(os.path.join(root, "data/chunk-000/file-000.parquet"))
    with pytest.raises(EnvError, match=r"data/chunk-000/file-000.parquet: missing \(episode 0's frames\)"):
        Dataset(root).open(32, 32, cameras=["front"])
    with pytest.raises(EnvError) as e:
        Dataset(fx("v30")).open(32, 32, state="observation.joints")
    assert e.value.kind == "unknown_field"
    assert "info.json: no feature 'observation.joints' for --state" in e.value.message and "observation.state" in e.value.message
    with pytest.raises(EnvError, match="no feature 'top' for --cameras"):
        Dataset(fx("v30")).open(32, 32, cameras=["top"])
    with pytest.raises(EnvError, match="not a LeRobot dataset root"):
        Dataset(str(tmp_path)).open(32, 32)


def test_truncated_video_is_an_error_naming_it(tmp_path):
    root = copy(tmp_path)
    p = os.path.join(root, "videos/observation.images.front/chunk-000/file-000.mp4")
    data = open(p, "rb").read()
    open(p, "wb").write(data[: len(data) // 2])
    d = Dataset(root)
    d.open(32, 32)
    with pytest.raises(EnvError) as e:
        d.start(2)
        read_all(d, 2)
    assert e.value.kind == "bad_video" and "file-000.mp4" in e.value.message


def test_reader_over_the_protocol():
    c = Client(module="heetr_env.lerobot", args=[fx("v30")])
    try:
        assert c.call({"op": "hello"})[0]["versions"]["pyarrow"]
        o = c.call({"op": "open", "height": 16, "width": 16, "cameras": ["wrist"], "max_episodes": 2})[0]
        assert [e["index"] for e in o["episodes"]] == [0, 1]
        assert c.call({"op": "start", "episode": 1})[0]["steps"] == 8
        h, b = c.call({"op": "next", "max": 100})
        assert (h["n"], h["done"]) == (8, True)
        assert b["image/wrist"].shape == (8, 16, 16, 3) and b["action"].dtype == np.float64
        with pytest.raises(ServerError) as e:
            c.call({"op": "start", "episode": 2})
        assert e.value.kind == "bad_request"
    finally:
        c.close()
