"""`python -m heetr_env.video`: video files behind the env protocol, for `heetr import video`.

Speaks the env server's framing and request loop (heetr_env.protocol, heetr_env.server.serve),
like heetr_env.robomimic; one process serves every file of an import, one file at a time:

  hello  {}                                   -> {protocol, server, python, versions}
  open   {path, height, width, fps?: float | null, camera}
         -> {file, codec, width, height, src_fps, fps, duration, frames, pix_fmt}: the stream's
            facts (decoding starts lazily); `fps` is the output rate (src_fps without --fps)
  next   {max}                                -> {n, done}, blob "image/<camera>" u8 [n, H, W, 3]:
            the next at most `max` output frames of the open file, resized and centre-cropped
            to H x W, resampled to `fps` by the nearest-frame rule (heetr_env.decode)
  close  {}

A file that cannot be read is an error reply of kind `bad_video` whose message names the file;
the importer reports it and goes on with the next file.
"""

from __future__ import annotations

import os
import sys

import numpy as np

from . import decode
from .suites import EnvError

MAX_REPLY_BYTES = 256 << 20


class Source:
    """The file being read: a generator of output frames."""

    def __init__(self):
        self.path = None
        self.frames = None
        self.camera = None
        self.size = None

    def close(self):
        if self.frames is not None:
            self.frames.close()
        self.frames = None

    def open(self, path: str, height: int, width: int, fps, camera: str) -> dict:
        self.close()
        try:
            info = decode.probe(path)
        except decode.VideoError as exc:
            raise EnvError("bad_video", str(exc)) from exc
        out_fps = float(fps) if fps else info.fps
        frames = decode.decode(path)
        if fps:
            frames = ((t, f) for _, t, f in decode.resample(frames, out_fps))
        self.path, self.camera, self.size = path, camera, (int(height), int(width))
        self.frames = (decode.fit(f, height, width) for _, f in frames)
        reply = info.as_dict()
        reply.update(file=os.path.abspath(path), src_fps=info.fps, fps=out_fps)
        del reply["path"]
        return reply

    def next(self, n: int):
        if self.frames is None:
            raise EnvError("bad_request", "'next' before 'open'")
        h, w = self.size
        n = max(1, min(int(n), MAX_REPLY_BYTES // (h * w * 3)))
        out = []
        done = False
        try:
            for _ in range(n):
                try:
                    out.append(next(self.frames))
                except StopIteration:
                    done = True
                    break
        except decode.VideoError as exc:
            self.close()
            raise EnvError("bad_video", str(exc)) from exc
        if done:
            self.close()
        arr = np.stack(out) if out else np.zeros((0, h, w, 3), np.uint8)
        return {"n": len(out), "done": done}, {f"image/{self.camera}": arr}


def main(argv=None) -> int:
    from . import PROTOCOL_VERSION, __version__
    from .server import _claim_stdout, serve

    out = _claim_stdout()
    inp = os.fdopen(sys.stdin.fileno(), "rb", buffering=0, closefd=False)
    src = Source()

    def handle(header: dict, _blobs: dict):
        op = header.get("op")
        if op == "hello":
            return {
                "protocol": PROTOCOL_VERSION,
                "server": __version__,
                "python": sys.version.split()[0],
                "versions": {**decode.versions(), "numpy": np.__version__, "heetr_env": __version__},
            }, {}
        if op == "open":
            try:
                path, h, w = str(header["path"]), int(header["height"]), int(header["width"])
                camera = str(header["camera"])
            except (KeyError, TypeError, ValueError) as exc:
                raise EnvError("bad_request", f"'open' needs path, height, width, camera: {exc}") from exc
            if h <= 0 or w <= 0:
                raise EnvError("bad_request", f"size {h}x{w} must be positive")
            return src.open(path, h, w, header.get("fps"), camera), {}
        if op == "next":
            return src.next(int(header.get("max", 64)))
        if op == "close":
            src.close()
            return {}, {}
        raise EnvError("bad_request", f"unknown op {op!r}")

    try:
        return serve(inp, out, handle)
    finally:
        src.close()


if __name__ == "__main__":
    sys.exit(main())
