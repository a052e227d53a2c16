"""Write small test videos with PyAV, for python/tests/test_video.py and the `heetr import video`
CLI tests (crates/heetr-cli/tests/import_video.rs).

Frame t is flat grey of level `level(t)` = 16 + 20 * t (mod 240) with a white 2-pixel bar at the
top, so a decoded frame's index can be read back from its mean colour even after lossy coding.

    python make_videos.py OUT.mp4 [--codec h264] [--frames 10] [--fps 10] [--size 48x64]
    python make_videos.py OUT.mp4 --truncate 0.5     # keep the first half of the bytes
"""

from __future__ import annotations

import argparse
import os
import sys
from fractions import Fraction

import numpy as np

# codec name for PyAV's encoder -> container suffix that holds it
CONTAINERS = {"libx264": "mp4", "h264": "mp4", "libx265": "mp4", "hevc": "mp4", "libsvtav1": "mp4", "mpeg4": "avi", "libvpx-vp9": "webm"}


def level(t: int) -> int:
    return (16 + 20 * t) % 240


def frame(t: int, h: int, w: int) -> np.ndarray:
    img = np.full((h, w, 3), level(t), np.uint8)
    img[:2] = 255
    return img


def index_of(img: np.ndarray) -> int:
    """The frame index whose level is nearest the mean of rows below the bar."""
    m = float(img[4:].mean())
    return int(np.argmin([abs(level(t) - m) for t in range(12)]))


def write(path: str, codec: str = "libx264", frames: int = 10, fps: int = 10, h: int = 48, w: int = 64) -> str:
    import av

    with av.open(path, mode="w") as out:
        s = out.add_stream(codec, rate=Fraction(fps))
        s.width, s.height = w, h
        s.pix_fmt = "yuv420p"
        if codec == "libx264":
            s.options = {"crf": "10", "preset": "ultrafast"}
        if codec == "libx265":
            s.options = {"crf": "10", "preset": "ultrafast", "x265-params": "log-level=error"}
        if codec == "libsvtav1":
            s.options = {"crf": "20", "preset": "12"}
        for t in range(frames):
            vf = av.VideoFrame.from_ndarray(frame(t, h, w), format="rgb24")
            for p in s.encode(vf):
                out.mux(p)
        for p in s.encode():
            out.mux(p)
    return path


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("out")
    ap.add_argument("--codec", default="libx264")
    ap.add_argument("--frames", type=int, default=10)
    ap.add_argument("--fps", type=int, default=10)
    ap.add_argument("--size", default="48x64", help="HxW")
    ap.add_argument("--truncate", type=float, default=None, help="keep this fraction of the bytes")
    a = ap.parse_args()
    h, w = (int(x) for x in a.size.split("x"))
    os.makedirs(os.path.dirname(os.path.abspath(a.out)), exist_ok=True)
    write(a.out, a.codec, a.frames, a.fps, h, w)
    if a.truncate is not None:
        data = open(a.out, "rb").read()
        open(a.out, "wb").write(data[: int(len(data) * a.truncate)])
    return 0


if __name__ == "__main__":
    sys.exit(main())
