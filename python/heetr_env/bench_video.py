"""Import speed of `heetr import video` against plain PyAV decoding of the same files.

    .venv/bin/python python/heetr_env/bench_video.py --heetr target/debug/heetr \
        [--videos 8] [--frames 300] [--size 240x320] [--codec libx264] [--rounds 3]

Writes `--videos` synthetic clips (moving gradients, so the codec has real work) into a temp
directory, then per round: (a) plain PyAV: open each file, decode every frame to an RGB ndarray
(`frame.to_ndarray(format="rgb24")`, threads AUTO), nothing else; (b) `heetr import video DIR
--out NEW_DIR` (decode, resize + centre-crop to 84x84, zstd MCAP write, fsync), timed end to end
by wall clock, process start and indexing included. Prints frames/s of both and the ratio
(import / plain); docs/BENCHMARKS.md quotes it.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from fractions import Fraction

import numpy as np


def make_clip(path: str, codec: str, frames: int, h: int, w: int, seed: int) -> None:
    import av

    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:h, 0:w]
    noise = rng.integers(0, 24, size=(h, w, 3), dtype=np.uint8)
    with av.open(path, mode="w") as out:
        s = out.add_stream(codec, rate=Fraction(30))
        s.width, s.height, s.pix_fmt = w, h, "yuv420p"
        if codec == "libx264":
            s.options = {"preset": "veryfast", "crf": "23"}
        if codec == "libsvtav1":
            s.options = {"preset": "10", "crf": "35"}
        for t in range(frames):
            img = np.stack([(xx + 3 * t) % 256, (yy + 2 * t) % 256, (xx + yy + t) % 256], -1).astype(np.uint8)
            img = img + noise
            for p in s.encode(av.VideoFrame.from_ndarray(img, format="rgb24")):
                out.mux(p)
        for p in s.encode():
            out.mux(p)


def plain_decode(files) -> int:
    import av

    n = 0
    for f in files:
        with av.open(f) as c:
            s = c.streams.video[0]
            s.thread_type = "AUTO"
            for frame in c.decode(s):
                frame.to_ndarray(format="rgb24")
                n += 1
    return n


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--heetr", required=True, help="the heetr binary")
    ap.add_argument("--videos", type=int, default=8)
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--size", default="240x320", help="HxW of the clips")
    ap.add_argument("--codec", default="libx264")
    ap.add_argument("--rounds", type=int, default=3)
    a = ap.parse_args()
    h, w = (int(x) for x in a.size.split("x"))
    tmp = tempfile.mkdtemp(prefix="heetr-bench-video-")
    try:
        src = os.path.join(tmp, "videos", "task")
        os.makedirs(src)
        files = []
        for i in range(a.videos):
            f = os.path.join(src, f"clip{i:02d}.mp4")
            make_clip(f, a.codec, a.frames, h, w, i)
            files.append(f)
        total = a.videos * a.frames
        print(f"{a.videos} clips x {a.frames} frames, {h}x{w} {a.codec}, {sum(map(os.path.getsize, files)) / 1e6:.1f} MB")
        ratios = []
        for r in range(a.rounds):
            t0 = time.perf_counter()
            n = plain_decode(files)
            plain = time.perf_counter() - t0
            assert n == total, (n, total)
            out = os.path.join(tmp, f"out{r}")
            t0 = time.perf_counter()
            p = subprocess.run([a.heetr, "import", "video", os.path.join(tmp, "videos"), "--out", out], capture_output=True, text=True)
            imp = time.perf_counter() - t0
            if p.returncode != 0:
                print(p.stdout, p.stderr, file=sys.stderr)
                return 1
            assert f"wrote {total} frames" in p.stdout, p.stdout
            ratio = (total / imp) / (total / plain)
            ratios.append(ratio)
            print(f"round {r}: plain PyAV {total / plain:.0f} frames/s ({plain:.2f} s), heetr import video {total / imp:.0f} frames/s ({imp:.2f} s): ratio {ratio:.2f}")
            shutil.rmtree(out)
        print(f"median ratio import / plain decode: {float(np.median(ratios)):.2f}")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
