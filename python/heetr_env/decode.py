"""Video decoding for the importers (`heetr import video`, `heetr import lerobot`), with PyAV.

PyAV's wheels bundle FFmpeg with its decoders (AV1 through libdav1d and FFmpeg's native av1,
H.264, HEVC, VP9, ...), so no system FFmpeg is needed (docs/IMPORT.md says why decoding is in
Python). The API is small on purpose; other importers may use it:

  probe(path) -> VideoInfo                      stream facts, without decoding
  decode(path, start=None, end=None)            (t_seconds, av.VideoFrame) in presentation order
  resample(frames, fps)                         the nearest-frame rule below, streaming
  nearest(frames, times, tolerance)             one frame per query time (LeRobot's timestamps)
  fit(frame, height, width) -> uint8 (H, W, 3)  resize to cover + centre crop, RGB
  VideoError                                    a file that cannot be read (kind `bad_video`)

Frame-rate rule (`resample`): output step k has time t_k = t_0 + k / fps, t_0 the first decoded
frame's time, for every t_k <= the last frame's time; step k is the source frame whose
presentation time is nearest t_k (the earlier one on a tie). Lower fps drops frames, higher fps
repeats them; no frames are blended.

Resize rule (`fit`): scale so the frame covers H x W (factor max(H/h, W/w), area filter when
shrinking, bicubic when growing), then cut the centre H x W. Aspect ratio is kept; nothing is
padded.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np

AV_PIN = "av==18.1.1"


class VideoError(Exception):
    """A video that cannot be decoded; the message names the file."""

    def __init__(self, path: str, what: str):
        super().__init__(f"{path}: {what}")
        self.path = path
        self.what = what


def _av():
    try:
        import av
    except ImportError as exc:  # pragma: no cover - depends on the venv
        from .suites import EnvError

        raise EnvError(
            "import_error",
            f"PyAV is not installed ({exc}); install it with `python -m pip install {AV_PIN}` "
            "(the pin in python/requirements.txt) or run scripts/setup_python.sh",
        ) from exc
    return av


@dataclass
class VideoInfo:
    path: str
    codec: str
    width: int
    height: int
    fps: float  # the stream's average frame rate (frames per second)
    duration: float | None  # seconds, from the container (None when it does not say)
    frames: int | None  # frame count the container states (0/None: unknown)
    pix_fmt: str | None

    def as_dict(self) -> dict:
        return dict(self.__dict__)


def _open(path: str):
    av = _av()
    if not os.path.exists(path):
        raise VideoError(path, "no such file")
    if os.path.isdir(path):
        raise VideoError(path, "is a directory, not a video file")
    try:
        container = av.open(path, mode="r")
    except (av.error.FFmpegError, OSError, UnicodeDecodeError) as exc:
        raise VideoError(path, f"not a readable video ({_why(exc)}); the file is corrupt, truncated or not a video") from exc
    if not container.streams.video:
        container.close()
        raise VideoError(path, "has no video stream")
    return container


def _why(exc) -> str:
    s = str(exc).strip() or type(exc).__name__
    # FFmpeg's messages end with the path again: "[Errno 1094995529] Invalid data ...: 'x.mp4'"
    return s


def probe(path: str) -> VideoInfo:
    container = _open(path)
    try:
        s = container.streams.video[0]
        rate = s.average_rate or s.guessed_rate or s.base_rate
        if not rate or float(rate) <= 0:
            raise VideoError(path, "the video stream states no frame rate")
        dur = None
        if s.duration is not None and s.time_base is not None:
            dur = float(s.duration * s.time_base)
        elif container.duration is not None:
            dur = container.duration / 1e6
        cc = s.codec_context
        return VideoInfo(
            path=path,
            codec=cc.name,
            width=int(cc.width),
            height=int(cc.height),
            fps=float(rate),
            duration=dur,
            frames=int(s.frames) or None,
            pix_fmt=cc.pix_fmt,
        )
    finally:
        container.close()


def decode(path: str, start: float | None = None, end: float | None = None, threads: bool = True):
    """Yield (time in seconds, av.VideoFrame) of the first video stream in presentation order.
    With `start`, seek to the keyframe before it and skip frames more than half a frame before
    it; with `end`, stop after the first frame past it. Errors are VideoError naming the file."""
    av = _av()
    container = _open(path)
    try:
        s = container.streams.video[0]
        if threads:
            s.thread_type = "AUTO"
        rate = float(s.average_rate or s.guessed_rate or 30)
        half = 0.5 / rate
        if start is not None and start > 0 and s.time_base is not None:
            container.seek(int(max(0.0, start - half) / s.time_base), stream=s, backward=True, any_frame=False)
        n = 0
        try:
            for frame in container.decode(s):
                t = frame.time
                if t is None:
                    t = n / rate
                n += 1
                if start is not None and t < start - half:
                    continue
                yield t, frame
                if end is not None and t > end + half:
                    break
        except av.error.FFmpegError as exc:
            raise VideoError(path, f"decoding failed after {n} frame(s) ({_why(exc)}); the file is corrupt or truncated") from exc
        if n == 0:
            raise VideoError(path, "has a video stream but no frame could be decoded; the file is corrupt or truncated")
    finally:
        container.close()


def resample(frames, fps: float):
    """Yield (k, t_k, frame): the nearest source frame for each t_k = t_0 + k / fps (module doc)."""
    if not fps or fps <= 0:
        raise ValueError(f"fps must be positive, not {fps}")
    it = iter(frames)
    try:
        t_prev, prev = next(it)
    except StopIteration:
        return
    t0 = t_prev
    k = 0
    for t, frame in it:
        # every target time nearer prev than frame (ties to the earlier) is prev's
        mid = (t_prev + t) / 2
        while t0 + k / fps <= mid + 1e-9:
            yield k, t0 + k / fps, prev
            k += 1
        t_prev, prev = t, frame
    while t0 + k / fps <= t_prev + 1e-9:
        yield k, t0 + k / fps, prev
        k += 1


def nearest(frames, times, tolerance: float):
    """Yield (i, frame) for each query time `times[i]` (ascending): the decoded frame nearest to
    it (the earlier one on a tie). A query farther than `tolerance` seconds from its nearest
    frame raises LookupError (LeRobot's decoder does the same, with its own tolerance)."""
    times = list(times)
    i = 0

    def check(q, t):
        if abs(t - q) > tolerance:
            raise LookupError(f"no frame within {tolerance:.4g} s of t = {q:.4f} s (nearest: {t:.4f} s)")

    prev = None
    for t, frame in frames:
        if i == len(times):
            return
        if prev is not None:
            mid = (prev[0] + t) / 2
            while i < len(times) and times[i] <= mid + 1e-9:
                check(times[i], prev[0])
                yield i, prev[1]
                i += 1
        prev = (t, frame)
    while i < len(times):
        if prev is None:
            raise LookupError(f"no frame decoded for t = {times[i]:.4f} s")
        check(times[i], prev[0])
        yield i, prev[1]
        i += 1


def cover_size(h: int, w: int, height: int, width: int) -> tuple[int, int]:
    """(rh, rw): the smallest scale of (h, w) that covers (height, width), aspect kept."""
    s = max(height / h, width / w)
    return max(height, int(math.floor(h * s + 0.5))), max(width, int(math.floor(w * s + 0.5)))


def fit(frame, height: int, width: int) -> np.ndarray:
    """An av.VideoFrame as uint8 (height, width, 3) RGB: resized to cover, centre-cropped."""
    h, w = frame.height, frame.width
    rh, rw = cover_size(h, w, height, width)
    if (rh, rw) == (h, w):
        rgb = frame.to_ndarray(format="rgb24")
    else:
        interp = "AREA" if rh < h else "BICUBIC"
        rgb = frame.reformat(width=rw, height=rh, format="rgb24", interpolation=interp).to_ndarray()
    y, x = (rh - height) // 2, (rw - width) // 2
    return np.ascontiguousarray(rgb[y : y + height, x : x + width])


def versions() -> dict:
    av = _av()
    return {"av": av.__version__, "ffmpeg_libavcodec": ".".join(map(str, av.library_versions["libavcodec"]))}
