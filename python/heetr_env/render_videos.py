"""Render Meta-World expert rollouts to a folder of video files, one folder per task, the way a
user's own videos would arrive (`heetr import video DIR` takes the task from the folder name).
It stands in for "your videos" in docs/IMPORT.md, "Pretrain on your own videos", and in the
`heetr import video` CLI test.

    python -m heetr_env.render_videos OUT --tasks reach,drawer-open --episodes 3 --only-successful
    python -m heetr_env.render_videos OUT --tasks reach --episodes 1 --max-steps 20 --size 64x64

The rollouts use the env server's own code (heetr_env.suites.metaworld: the same variations,
upright corner camera and speed-fixed renderer; heetr_env.experts: the scripted expert with the
goal injected) in this process, no server: episode i of a task starts from train variation i,
as `heetr collect` does, and ends once success has held for --success-hold steps or after
--max-steps actions. With --only-successful a failed rollout is not written and the next
variation is tried, until --episodes videos exist (at most 3x --episodes attempts).

Output: OUT/<task>-v3/<task>-v3_<variation:03d>.mp4, encoded with PyAV (H.264, yuv420p, one
video frame per control step, at --fps; default Meta-World's control rate, 80). Each file is
written to a hidden temp name and renamed when complete; a rerun skips the files already there.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from fractions import Fraction

import numpy as np

CODECS = {"h264": "libx264", "hevc": "libx265", "av1": "libsvtav1", "vp9": "libvpx-vp9"}
SUFFIX = {"libx264": ".mp4", "libx265": ".mp4", "libsvtav1": ".mp4", "libvpx-vp9": ".webm"}


def parse_size(s: str) -> tuple[int, int]:
    h, _, w = s.lower().partition("x")
    try:
        hw = (int(h), int(w or h))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--size {s}: use HxW, e.g. 128x128") from None
    if hw[0] < 16 or hw[1] < 16 or hw[0] % 2 or hw[1] % 2:
        raise argparse.ArgumentTypeError(f"--size {s}: height and width must be even and >= 16 (yuv420p)")
    return hw


def rollout(env, variation: int, max_steps: int, success_hold: int) -> tuple[list[np.ndarray], bool]:
    """Frames of one expert rollout from train variation `variation` and whether it succeeded.
    The stopping rule of `heetr collect` (crates/heetr-collect/src/rollout.rs): a frame per
    observation, stop after `success_hold` consecutive successes or `max_steps` actions."""
    header, blobs = env.reset("train", variation, False)
    cam = f"image/{env.cameras[0]}"
    frames = [blobs[cam]]
    held, success = 0, False
    while True:
        if header["success"]:
            held += 1
            success = True
        else:
            held = 0
        if held >= success_hold or header["truncated"] or header["t"] >= max_steps:
            return frames, success
        header, blobs = env.step(env.expert_action(), False)
        frames.append(blobs[cam])


def encode(path: str, frames: list[np.ndarray], fps: int, codec: str, crf: int) -> None:
    """Write `frames` (HxWx3 uint8) to `path` atomically (hidden temp file, then rename)."""
    import av

    d, name = os.path.split(path)
    tmp = os.path.join(d, f".{name}.{os.getpid()}.tmp{SUFFIX[codec]}")
    try:
        with av.open(tmp, mode="w") as out:
            s = out.add_stream(codec, rate=Fraction(fps))
            s.height, s.width = frames[0].shape[:2]
            s.pix_fmt = "yuv420p"
            opts = {"crf": str(crf)}
            if codec == "libx265":
                opts["x265-params"] = "log-level=error"
            if codec == "libsvtav1":
                opts["preset"] = "12"
            s.options = opts
            for img in frames:
                for p in s.encode(av.VideoFrame.from_ndarray(np.ascontiguousarray(img), format="rgb24")):
                    out.mux(p)
            for p in s.encode():
                out.mux(p)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("out", help="output folder (created): OUT/<task>/<clip>.mp4")
    ap.add_argument("--tasks", required=True, help="Meta-World tasks, comma separated (reach or reach-v3)")
    ap.add_argument("--episodes", type=int, default=3, help="videos per task")
    ap.add_argument("--size", type=parse_size, default=(128, 128), help="rendered frame size HxW (default 128x128)")
    ap.add_argument("--camera", default="corner", help="Meta-World camera (default corner)")
    ap.add_argument("--fps", type=int, default=80, help="video frame rate (default 80: one frame per control step)")
    ap.add_argument("--codec", choices=sorted(CODECS), default="h264")
    ap.add_argument("--crf", type=int, default=23, help="constant rate factor (default 23, x264's)")
    ap.add_argument("--max-steps", type=int, default=500, help="actions per rollout at most (default 500)")
    ap.add_argument("--success-hold", type=int, default=10, help="stop once success held this long (default 10)")
    ap.add_argument("--only-successful", action="store_true", help="write only rollouts that succeeded")
    a = ap.parse_args(argv)
    if a.episodes < 1:
        ap.error("--episodes must be >= 1")

    # headless offscreen GL, as the env server (MUJOCO_GL=osmesa where EGL has no device)
    os.environ.setdefault("MUJOCO_GL", "egl")
    import warnings

    # Meta-World's policies warn "Constant(s) may be too high" on every construction.
    warnings.filterwarnings("ignore", category=UserWarning)
    from .suites import EnvError
    from .suites import metaworld as mw

    codec = CODECS[a.codec]
    try:
        tasks = [mw.canonical_task(t.strip()) for t in a.tasks.split(",") if t.strip()]
    except EnvError as e:
        print(f"render_videos: --tasks: {e.message}", file=sys.stderr)
        return 2
    if not tasks:
        ap.error("--tasks is empty")
    written = skipped = failed = 0
    t0 = time.time()
    for task in tasks:
        folder = os.path.join(a.out, task)
        os.makedirs(folder, exist_ok=True)
        env = None
        kept, variation = 0, 0
        while kept < a.episodes and variation < 3 * a.episodes:
            path = os.path.join(folder, f"{task}_{variation:03d}{SUFFIX[codec]}")
            variation += 1
            if os.path.exists(path):
                kept += 1
                skipped += 1
                continue
            if env is None:
                env = mw.make(task, [a.camera], a.size[0], a.size[1], min(a.max_steps, mw.MAX_STEPS), {})
            frames, success = rollout(env, variation - 1, a.max_steps, a.success_hold)
            if a.only_successful and not success:
                failed += 1
                print(f"{task} variation {variation - 1}: the expert failed; not written", flush=True)
                continue
            encode(path, frames, a.fps, codec, a.crf)
            kept += 1
            written += 1
            print(f"{path}: {len(frames)} frames{'' if success else ' (no success)'}", flush=True)
        if env is not None:
            env.close()
        if kept < a.episodes:
            print(f"render_videos: {task}: only {kept} of {a.episodes} rollouts succeeded in {variation} tries", file=sys.stderr)
            return 1
    print(
        f"{a.out}: {written} videos written, {skipped} already there, {failed} failed rollouts skipped, "
        f"{len(tasks)} tasks, {time.time() - t0:.1f} s",
        flush=True,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
