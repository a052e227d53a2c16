"""Write small ROS 2 bags (MCAP storage) with distinctive values, using the MCAP ROS 2 writer
(`mcap_ros2.writer.Writer`) and the real message definitions as `ros2msg` schema text, as
rosbag2 stores them (tests of `heetr import rosbag`).

    python python/tests/make_rosbag.py OUT [--variant good|gap|dir|truncated|bgr|mono|jpeg|big]
    python python/tests/make_rosbag.py OUT --frames 600 --hw 480x640     # benchmark size (jpeg wrist)

OUT is an .mcap file, or for --variant dir a rosbag2 directory (metadata.yaml + 2 .mcap files).

Streams (t0 = 1_700_000_000 s; all times are log times = publish times, in ns):
  /cam/front/image_raw           sensor_msgs/msg/Image rgb8 8x8, frame k at t0 + k * 100 ms, k < FRAMES
  /cam/wrist/image_raw/compressed sensor_msgs/msg/CompressedImage png 8x8, frame k at t0 + 30 ms + k * 100 ms
  /joint_states                  sensor_msgs/msg/JointState, names [j2, j0, j1] (not sorted), message m at
                                 t0 + 150 ms + m * 20 ms; position of joint jN = 10 * N + m / 64
                                 velocity = -position; effort empty
  /cmd_vel                       geometry_msgs/msg/Twist at t0 + m * 50 ms: linear (m/8, -m/8, 0.5),
                                 angular (0, 0, m/16)
  /chatter                       std_msgs/msg/String (an unmapped topic)
Pixels: pixel(cam, k, y, x, c) = (cam * 50 + k * 3 + y * 5 + x * 11 + c * 17) % 256 (row 0 on top), cam 0 front,
1 wrist. With the front camera as the clock, frames 0 and 1 have no joint state yet (and frame 0 no
wrist frame): 2 leading frames are dropped; step s is front frame k = s + 2.
Variants: gap = FRAMES more front/wrist/joint/cmd messages after a 5 s pause (two segments with
--split-gap); bgr / mono = the front camera in bgr8 / mono8 (mono: channel 0's value); jpeg = the
wrist camera as jpeg; big = the front camera 16x12 (H x W) rgb8 (resize test); truncated = the
file cut to 60 % of its bytes; dir = the messages split at t0 + 1 s into two files of a rosbag2
directory.
"""

from __future__ import annotations

import argparse
import io
import os

import numpy as np
from mcap_ros2.writer import Writer
from PIL import Image

FRAMES = 20
T0 = 1_700_000_000 * 10**9
MS = 10**6
SEP = "=" * 80 + "\n"

TIME = "int32 sec\nuint32 nanosec\n"
HEADER = "builtin_interfaces/Time stamp\nstring frame_id\n"
DEFS = {
    "sensor_msgs/msg/Image": (
        "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\nuint32 step\n"
        "uint8[] data\n" + SEP + "MSG: std_msgs/Header\n" + HEADER + SEP + "MSG: builtin_interfaces/Time\n" + TIME
    ),
    "sensor_msgs/msg/CompressedImage": (
        "std_msgs/Header header\nstring format\nuint8[] data\n"
        + SEP + "MSG: std_msgs/Header\n" + HEADER + SEP + "MSG: builtin_interfaces/Time\n" + TIME
    ),
    "sensor_msgs/msg/JointState": (
        "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n"
        + SEP + "MSG: std_msgs/Header\n" + HEADER + SEP + "MSG: builtin_interfaces/Time\n" + TIME
    ),
    "geometry_msgs/msg/Twist": (
        "Vector3  linear\nVector3  angular\n" + SEP + "MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n"
    ),
    "std_msgs/msg/String": "string data\n",
}
JOINTS = ["j2", "j0", "j1"]


def pixels(cam: int, k: int, h: int = 8, w: int = 8) -> np.ndarray:
    y = np.arange(h).reshape(h, 1, 1)
    x = np.arange(w).reshape(1, w, 1)
    c = np.arange(3).reshape(1, 1, 3)
    return ((cam * 50 + k * 3 + y * 5 + x * 11 + c * 17) % 256).astype(np.uint8)


def header(t: int, frame: str) -> dict:
    return {"stamp": {"sec": t // 10**9, "nanosec": t % 10**9}, "frame_id": frame}


def messages(variant: str, frames: int = FRAMES, hw=(8, 8)):
    """(log time, topic, type, message dict) in time order."""
    FRAMES = frames  # noqa: N806 - the module constant, overridable for benchmarks
    out = []
    rounds = 2 if variant == "gap" else 1
    for r in range(rounds):
        off = r * (FRAMES * 100 * MS + 5000 * MS)
        for k in range(FRAMES):
            kk = r * FRAMES + k
            t = T0 + off + k * 100 * MS
            if variant == "big":
                img = pixels(0, kk, 16, 12)
            else:
                img = pixels(0, kk, *hw)
            enc, data, h, w = "rgb8", img, img.shape[0], img.shape[1]
            if variant == "bgr":
                enc, data = "bgr8", img[:, :, ::-1]
            elif variant == "mono":
                enc, data = "mono8", img[:, :, :1]
            ch = data.shape[2]
            # rows padded to a step larger than width * channels, as some drivers do
            step = w * ch + 4
            rows = np.zeros((h, step), dtype=np.uint8)
            rows[:, : w * ch] = np.ascontiguousarray(data).reshape(h, w * ch)
            out.append((t, "/cam/front/image_raw", "sensor_msgs/msg/Image", {
                "header": header(t, "front"), "height": h, "width": w, "encoding": enc, "is_bigendian": 0,
                "step": step, "data": rows.tobytes(),
            }))
            tw = t + 30 * MS
            buf = io.BytesIO()
            fmt = "jpeg" if variant == "jpeg" else "png"
            Image.fromarray(pixels(1, kk, *hw)).save(buf, format="JPEG" if fmt == "jpeg" else "PNG", quality=95)
            out.append((tw, "/cam/wrist/image_raw/compressed", "sensor_msgs/msg/CompressedImage", {
                "header": header(tw, "wrist"), "format": fmt, "data": buf.getvalue(),
            }))
        span = FRAMES * 100 * MS
        for m in range(span // (20 * MS)):
            mm = r * (span // (20 * MS)) + m
            t = T0 + off + 150 * MS + m * 20 * MS
            pos = [10 * int(j[1]) + mm / 64 for j in JOINTS]
            out.append((t, "/joint_states", "sensor_msgs/msg/JointState", {
                "header": header(t, ""), "name": JOINTS, "position": pos, "velocity": [-p for p in pos], "effort": [],
            }))
        for m in range(span // (50 * MS)):
            mm = r * (span // (50 * MS)) + m
            t = T0 + off + m * 50 * MS
            out.append((t, "/cmd_vel", "geometry_msgs/msg/Twist", {
                "linear": {"x": mm / 8, "y": -mm / 8, "z": 0.5}, "angular": {"x": 0.0, "y": 0.0, "z": mm / 16},
            }))
        out.append((T0 + off + 5 * MS, "/chatter", "std_msgs/msg/String", {"data": "hello"}))
    out.sort(key=lambda x: x[0])
    return out


def write_file(path: str, msgs, chunk_size: int = 16 * 1024) -> None:
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=chunk_size)
        schemas = {}
        for t, topic, typ, msg in msgs:
            if typ not in schemas:
                schemas[typ] = w.register_msgdef(typ, DEFS[typ])
            w.write_message(topic, schemas[typ], msg, log_time=t, publish_time=t)
        w.finish()


METADATA = """rosbag2_bagfile_information:
  version: 5
  storage_identifier: mcap
  duration:
    nanoseconds: 1900000000
  starting_time:
    nanoseconds_since_epoch: {t0}
  message_count: {count}
  relative_file_paths:
    - {name}_0.mcap
    - {name}_1.mcap
  compression_format: ""
  compression_mode: ""
"""


def write(out: str, variant: str = "good", frames: int = FRAMES, hw=(8, 8)) -> None:
    msgs = messages(variant, frames, hw)
    if variant == "dir":
        os.makedirs(out, exist_ok=True)
        name = os.path.basename(os.path.normpath(out))
        cut = T0 + 1000 * MS
        write_file(os.path.join(out, f"{name}_0.mcap"), [m for m in msgs if m[0] < cut])
        write_file(os.path.join(out, f"{name}_1.mcap"), [m for m in msgs if m[0] >= cut])
        with open(os.path.join(out, "metadata.yaml"), "w") as f:
            f.write(METADATA.format(t0=T0, count=len(msgs), name=name))
        return
    write_file(out, msgs, 16 * 1024 if hw == (8, 8) else 4 << 20)
    if variant == "truncated":
        size = os.path.getsize(out)
        with open(out, "r+b") as f:
            f.truncate(int(size * 0.6))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("out")
    ap.add_argument("--variant", default="good", choices=["good", "gap", "dir", "truncated", "bgr", "mono", "jpeg", "big"])
    ap.add_argument("--frames", type=int, default=FRAMES, help="front-camera frames (10 Hz)")
    ap.add_argument("--hw", default="8x8", help="camera frame size HxW")
    a = ap.parse_args()
    h, w = (int(x) for x in a.hw.split("x"))
    write(a.out, a.variant, a.frames, (h, w))


if __name__ == "__main__":
    main()
