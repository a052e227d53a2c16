"""Video decoding (heetr_env.decode) and the video reader (heetr_env.video): the pinned PyAV
wheel's codecs (AV1, H.264, HEVC encoded here and decoded back), the frame-rate and resize
rules, nearest-timestamp lookup, and clear errors for files that cannot be read.
Run: .venv/bin/python -m pytest python/tests/test_video.py"""

import os
import sys
from fractions import Fraction

import numpy as np
import pytest

av = pytest.importorskip("av")

from heetr_env import decode  # noqa: E402
from heetr_env.client import Client, ServerError  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import make_videos  # noqa: E402

# (encoder in the wheel, the decoder FFmpeg picks for its stream, container)
CODECS = [
    ("libsvtav1", "libdav1d", "mp4"),  # AV1: LeRobot's default codec
    ("libx264", "h264", "mp4"),
    ("libx265", "hevc", "mp4"),
    ("libvpx-vp9", "vp9", "webm"),
    ("mpeg4", "mpeg4", "avi"),
    ("libsvtav1", "libdav1d", "mkv"),
]


def test_pinned_wheel_is_the_one_in_requirements():
    req = open(os.path.join(os.path.dirname(__file__), "..", "requirements.txt")).read()
    assert f"av=={av.__version__}" in req and decode.AV_PIN == f"av=={av.__version__}"


@pytest.mark.parametrize("encoder,decoder,ext", CODECS)
def test_codec_round_trip(tmp_path, encoder, decoder, ext):
    # every encoder is in the pinned wheel: a wheel without one fails here, by name
    av.codec.Codec(encoder, "w")
    path = make_videos.write(str(tmp_path / f"v.{ext}"), encoder, frames=10, fps=10, h=48, w=64)
    info = decode.probe(path)
    assert (info.codec, info.width, info.height, info.fps) == (decoder, 64, 48, 10.0)
    got = list(decode.decode(path))
    assert [round(t, 6) for t, _ in got] == [round(0.1 * k, 6) for k in range(10)]
    frames = [decode.fit(f, 48, 64) for _, f in got]
    assert [make_videos.index_of(f) for f in frames] == list(range(10))
    # lossy, but close: flat grey frames come back within a few levels
    for t, f in enumerate(frames):
        assert abs(float(f[8:].mean()) - make_videos.level(t)) < 4, (encoder, t)


def test_resample_is_nearest_frame_by_timestamp(tmp_path):
    path = make_videos.write(str(tmp_path / "v.mp4"), "libx264", frames=10, fps=10, h=32, w=32)

    def picked(fps):
        return [make_videos.index_of(decode.fit(f, 32, 32)) for _, _, f in decode.resample(decode.decode(path), fps)]

    assert picked(10) == list(range(10))
    assert picked(5) == [0, 2, 4, 6, 8]
    assert picked(3) == [0, 3, 7]  # t = 0, 1/3, 2/3 -> frames at 0.0, 0.3, 0.7
    # t = 0.05 is halfway between frames 0 and 1: the earlier one wins
    assert picked(20) == [0, 0, 1, 1, 2, 2, 3, 3, 4, 4, 5, 5, 6, 6, 7, 7, 8, 8, 9]


def test_nearest_and_its_tolerance():
    frames = [(0.1 * k, k) for k in range(5)]
    assert [f for _, f in decode.nearest(iter(frames), [0.0, 0.12, 0.26, 0.4], 0.06)] == [0, 1, 3, 4]
    with pytest.raises(LookupError, match="t = 0.6000"):
        list(decode.nearest(iter(frames), [0.3, 0.6], 0.06))


def test_fit_covers_then_crops_the_centre():
    assert decode.cover_size(48, 64, 84, 84) == (84, 112)
    assert decode.cover_size(100, 50, 84, 84) == (168, 84)
    # four vertical bands, 16 columns each; covering 84x84 scales them to 28 and cuts 14 each side
    img = np.zeros((48, 64, 3), np.uint8)
    for b, c in enumerate([(200, 0, 0), (0, 200, 0), (0, 0, 200), (200, 200, 200)]):
        img[:, 16 * b : 16 * (b + 1)] = c
    out = decode.fit(av.VideoFrame.from_ndarray(img, format="rgb24"), 84, 84)
    assert out.shape == (84, 84, 3) and out.dtype == np.uint8
    for x, c in [(5, (200, 0, 0)), (28, (0, 200, 0)), (56, (0, 0, 200)), (78, (200, 200, 200))]:
        assert tuple(out[40, x]) == c, x
    # same size: untouched
    assert np.array_equal(decode.fit(av.VideoFrame.from_ndarray(img, format="rgb24"), 48, 64), img)


def test_unreadable_files_name_the_file(tmp_path):
    junk = tmp_path / "junk.mp4"
    junk.write_bytes(os.urandom(2000))
    with pytest.raises(decode.VideoError, match="junk.mp4: not a readable video"):
        decode.probe(str(junk))
    with pytest.raises(decode.VideoError, match="no such file"):
        decode.probe(str(tmp_path / "missing.mp4"))
    empty = tmp_path / "empty.webm"
    empty.write_bytes(b"")
    with pytest.raises(decode.VideoError, match="empty.webm"):
        decode.probe(str(empty))
    # an mp4 cut in half loses its index (moov at the end): unreadable, not a short video
    path = make_videos.write(str(tmp_path / "cut.mp4"), "libx264", frames=30, fps=10)
    data = open(path, "rb").read()
    open(path, "wb").write(data[: len(data) // 2])
    with pytest.raises(decode.VideoError, match="cut.mp4"):
        decode.probe(path)
        list(decode.decode(path))


def test_reader_over_the_protocol(tmp_path):
    path = make_videos.write(str(tmp_path / "clip.mkv"), "libsvtav1", frames=10, fps=10, h=48, w=64)
    bad = tmp_path / "bad.avi"
    bad.write_bytes(b"RIFF" + os.urandom(500))
    c = Client(module="heetr_env.video")
    try:
        assert c.call({"op": "hello"})[0]["versions"]["av"] == av.__version__
        o = c.call({"op": "open", "path": path, "height": 32, "width": 32, "fps": 5, "camera": "corner"})[0]
        assert (o["codec"], o["src_fps"], o["fps"], o["width"], o["height"]) == ("libdav1d", 10.0, 5.0, 64, 48)
        h, b = c.call({"op": "next", "max": 3})
        assert (h["n"], h["done"]) == (3, False) and b["image/corner"].shape == (3, 32, 32, 3)
        idx = [make_videos.index_of(f) for f in b["image/corner"]]
        h, b = c.call({"op": "next", "max": 3})
        assert (h["n"], h["done"]) == (2, True)
        assert idx + [make_videos.index_of(f) for f in b["image/corner"]] == [0, 2, 4, 6, 8]
        with pytest.raises(ServerError) as e:
            c.call({"op": "open", "path": str(bad), "height": 32, "width": 32, "camera": "corner"})
        assert e.value.kind == "bad_video" and "bad.avi" in str(e.value)
        # the reader keeps serving after a bad file
        o = c.call({"op": "open", "path": path, "height": 32, "width": 32, "fps": None, "camera": "corner"})[0]
        assert o["fps"] == 10.0
        assert c.call({"op": "next", "max": 100})[0]["n"] == 10
    finally:
        c.close()
