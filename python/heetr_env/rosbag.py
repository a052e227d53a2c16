"""`python -m heetr_env.rosbag`: ROS 2 bags (MCAP storage) behind the env protocol.

`heetr import rosbag` (Rust) parses the mapping TOML, starts this module and asks it for the
synchronised steps of each episode in chunks. It speaks the env server's framing and request
loop (heetr_env.protocol, heetr_env.server.serve); only the ops differ:

  hello   {}                                  -> {protocol, server, python, versions}
  open    {bags: [path], mapping: {...}, size: [H, W], split_gap: float | null}
          -> per bag its files and topics, and the episodes (segments) with their steps,
             dropped leading frames, times, control rate and vector names, after reading every
             mapped message once (so a truncated file or a missing field fails here, before
             anything is written)
  start   {index}                             -> {index, steps}: read that episode from its first step
  next    {max}                               -> {n, done} and the next n <= max steps as blobs
             "image/<camera>" u8 [n, H, W, 3], "proprio" f64 [n, D], "action" f64 [n, A] (those the
             mapping holds); the chunked-item protocol of heetr-env's stream::next_chunk
  episode {index, start, stop}                -> the same blobs for steps [start, stop)
  close   {}

Decoding: `mcap` (the MCAP reader) + `mcap-ros2-support` (CDR with the bag's own `ros2msg`
schema text), no ROS install. Images: sensor_msgs/msg/Image (rgb8, bgr8, mono8, rgba8, bgra8)
and sensor_msgs/msg/CompressedImage (jpeg, png; Pillow decodes), centre-cropped to the target
aspect ratio and resized with Pillow's bilinear filter (antialiased when shrinking); a frame
already at the target size is copied unchanged.

Clock and sync (docs/IMPORT.md): every stream is timed by the message's log time (when rosbag2
received it; geometry_msgs/Twist has no header stamp, so the one clock all messages share). One
step per message of the primary camera; every other stream contributes its latest message with
log time <= the frame's. Frames before every stream has sent its first message are dropped (the
count is reported per episode). A gap between consecutive primary frames longer than split_gap
seconds starts a new episode.

Errors are replies with a kind (`not_found`, `not_mcap`, `truncated`, `bad_layout`,
`missing_topic`, `bad_type`, `bad_field`, `bad_image`, `empty`, `import_error`, `bad_request`) and
a message that names the file, the topic or field, and the fix.
"""

from __future__ import annotations

import io
import math
import os
import re
import sys

import numpy as np

from .suites import EnvError

MCAP_PINS = "mcap==1.6.0 mcap-ros2-support==0.6.0"
IMAGE = "sensor_msgs/msg/Image"
COMPRESSED = "sensor_msgs/msg/CompressedImage"
JOINT_STATE = "sensor_msgs/msg/JointState"
RAW_ENCODINGS = {"rgb8": 3, "bgr8": 3, "mono8": 1, "rgba8": 4, "bgra8": 4}
MAX_REPLY_BYTES = 512 << 20
MCAP_MAGIC = b"\x89MCAP0\r\n"
RECOVER = "recover what was recorded with the mcap CLI: `mcap recover {file} -o recovered.mcap`, then import recovered.mcap"


def _libs():
    try:
        from mcap.reader import make_reader
        from mcap_ros2.decoder import DecoderFactory
    except ImportError as exc:
        raise EnvError(
            "import_error",
            f"mcap / mcap-ros2-support are not installed in {sys.executable} ({exc}); install them with "
            f"`{sys.executable} -m pip install {MCAP_PINS}` (the pins in python/requirements.txt) "
            "or run scripts/setup_python.sh",
        ) from exc
    return make_reader, DecoderFactory


def _versions() -> dict:
    out = {"numpy": np.__version__}
    for mod, name in (("mcap", "mcap"), ("mcap_ros2", "mcap_ros2_support"), ("PIL", "pillow")):
        try:
            m = __import__(mod)
            out[name] = getattr(m, "__version__", "unknown")
        except ImportError:
            pass
    return out


# ---------------------------------------------------------------------------------------------
# bag layout


def bag_files(bag: str) -> list[str]:
    """The .mcap files of a bag: the file itself, or a rosbag2 directory's files in the order its
    metadata.yaml lists them (`relative_file_paths`; sorted *.mcap without a metadata.yaml)."""
    if not os.path.exists(bag):
        raise EnvError("not_found", f"{bag}: no such file or directory; pass a rosbag2 directory or an .mcap file")
    if os.path.isfile(bag):
        return [bag]
    meta = os.path.join(bag, "metadata.yaml")
    if os.path.isfile(meta):
        with open(meta, encoding="utf-8") as f:
            text = f.read()
        storage = re.search(r"^\s*storage_identifier:\s*['\"]?([A-Za-z0-9_]+)", text, re.M)
        if storage and storage.group(1) != "mcap":
            raise EnvError(
                "bad_layout",
                f"{meta}: storage_identifier is {storage.group(1)}, not mcap; convert the bag with "
                f"`ros2 bag convert -i {bag} -o out.yaml` (out.yaml: output_bags: [{{uri: {bag}-mcap, storage_id: mcap}}])",
            )
        files = _relative_file_paths(text)
        if files:
            paths = [os.path.join(bag, p) for p in files]
            missing = [p for p in paths if not os.path.isfile(p)]
            if missing:
                raise EnvError(
                    "not_found",
                    f"{meta} lists {missing[0]}, which does not exist; restore the file or remove it from relative_file_paths",
                )
            return paths
    paths = sorted(os.path.join(bag, p) for p in os.listdir(bag) if p.endswith(".mcap"))
    if not paths:
        raise EnvError("bad_layout", f"{bag}: a directory without .mcap files; pass a rosbag2 directory (metadata.yaml + .mcap) or an .mcap file")
    return paths


def _relative_file_paths(text: str) -> list[str]:
    """`relative_file_paths:` followed by `- name` lines (rosbag2's metadata.yaml; no PyYAML)."""
    out, inside, indent = [], False, 0
    for line in text.splitlines():
        if not inside:
            m = re.match(r"^(\s*)relative_file_paths:\s*$", line)
            if m:
                inside, indent = True, len(m.group(1))
            continue
        m = re.match(r"^(\s*)-\s*['\"]?([^'\"]+?)['\"]?\s*$", line)
        if m and len(m.group(1)) >= indent:
            out.append(m.group(2))
        elif line.strip():
            break
    return out


def _open_mcap(path: str):
    make_reader, DecoderFactory = _libs()
    with open(path, "rb") as f:
        head = f.read(len(MCAP_MAGIC))
    if head != MCAP_MAGIC:
        raise EnvError("not_mcap", f"{path}: not an MCAP file (no MCAP magic); rosbag2 bags in MCAP storage are needed")
    stream = open(path, "rb")  # noqa: SIM115 - kept open for the reader's seeks
    reader = make_reader(stream, decoder_factories=[DecoderFactory()])
    try:
        summary = reader.get_summary()
    except Exception as exc:  # noqa: BLE001 - any failure reading the footer means a cut-off file
        stream.close()
        raise EnvError(
            "truncated",
            f"{path}: truncated MCAP file (no valid footer or summary: {str(exc)[:60]}); the recording was cut off; "
            + RECOVER.format(file=path),
        ) from exc
    if summary is None:
        stream.close()
        raise EnvError(
            "truncated",
            f"{path}: MCAP file without a summary section (not indexed); " + RECOVER.format(file=path),
        )
    return stream, reader, summary


# ---------------------------------------------------------------------------------------------
# fields and images


def _fields(msg) -> list[str]:
    """The field names of a decoded message (mcap_ros2's classes keep them in __slots__)."""
    slots = getattr(type(msg), "__slots__", None)
    if isinstance(slots, (list, tuple)) and slots:
        return list(slots)
    return list(vars(msg).keys()) if hasattr(msg, "__dict__") else []


def _is_message(value) -> bool:
    return bool(_fields(value)) and not isinstance(value, (str, bytes, list, tuple, np.ndarray))


def _flatten(value, name: str, names: list[str], out: list[float]) -> bool:
    if isinstance(value, bool):
        out.append(float(value))
        names.append(name)
        return True
    if isinstance(value, (int, float, np.integer, np.floating)):
        out.append(float(value))
        names.append(name)
        return True
    if isinstance(value, (list, tuple, np.ndarray)) or type(value).__name__ == "array":
        for i, v in enumerate(value):
            if not _flatten(v, f"{name}[{i}]", names, out):
                return False
        return True
    if _is_message(value):
        for k in _fields(value):
            if not _flatten(getattr(value, k), f"{name}.{k}" if name else k, names, out):
                return False
        return True
    return False


class Stream:
    """One mapped low-dimensional stream (proprio or action): topic, fields, optional joints."""

    def __init__(self, role: str, spec: dict, where: str):
        self.role = role
        self.topic = spec["topic"]
        self.fields = list(spec.get("fields") or [])
        self.joints = spec.get("joints")
        self.where = where  # "FILE" (the mapping) for messages
        self.type = None
        self.names: list[str] | None = None
        self.times: list[int] = []
        self.values: list[np.ndarray] = []
        self._first_joints: list[str] | None = None

    def setup(self, type_name: str):
        self.type = type_name
        if not self.fields:
            if type_name != JOINT_STATE:
                raise EnvError(
                    "bad_field",
                    f"{self.where}: [{self.role}] topic {self.topic} is {type_name}: name the fields to take "
                    f"(fields = [\"...\"]); only {JOINT_STATE} has a default (position)",
                )
            self.fields = ["position"]
        if self.joints is not None and type_name != JOINT_STATE:
            raise EnvError(
                "bad_field", f"{self.where}: [{self.role}] joints is only for {JOINT_STATE} topics, and {self.topic} is {type_name}"
            )

    def extract(self, msg, log_time: int, bag_file: str):
        names, out = [], []
        for path in self.fields:
            value, walked = msg, []
            for part in path.split("."):
                if not _is_message(value):
                    raise EnvError(
                        "bad_field",
                        f"{bag_file}: topic {self.topic} ({self.type}) has no field {path!r} (mapping [{self.role}] "
                        f"fields in {self.where}): {'.'.join(walked)} is a {type(value).__name__}, not a message",
                    )
                if part not in _fields(value):
                    where = f"the fields of {'.'.join(walked)}" if walked else "its fields"
                    raise EnvError(
                        "bad_field",
                        f"{bag_file}: topic {self.topic} ({self.type}) has no field {path!r} (mapping [{self.role}] "
                        f"fields in {self.where}); {where}: {', '.join(_fields(value))}",
                    )
                walked.append(part)
                value = getattr(value, part)
            if self.type == JOINT_STATE and path in ("position", "velocity", "effort"):
                value, jnames = self._joints(msg, path, value, log_time, bag_file)
                names += [f"{j}" if len(self.fields) == 1 else f"{path}.{j}" for j in jnames]
                out += list(value)
                continue
            n0 = len(out)
            if not _flatten(value, path, names, out):
                raise EnvError(
                    "bad_field",
                    f"{bag_file}: topic {self.topic} field {path!r} is not numeric ({type(value).__name__}); map a number, "
                    "an array of numbers or a message of numbers",
                )
            if len(out) == n0:
                raise EnvError("bad_field", f"{bag_file}: topic {self.topic} field {path!r} is empty at log time {log_time}")
        vec = np.asarray(out, dtype=np.float64)
        if self.names is None:
            self.names = names
        elif len(names) != len(self.names):
            raise EnvError(
                "bad_field",
                f"{bag_file}: topic {self.topic} gives {len(names)} values at log time {log_time} but {len(self.names)} "
                f"before; the {self.role} width must stay constant (list joints = [...] to fix the set)",
            )
        bad = np.argwhere(~np.isfinite(vec)).reshape(-1)
        if len(bad):
            raise EnvError(
                "bad_field",
                f"{bag_file}: topic {self.topic} has a non-finite value ({vec[bad[0]]}) in {self.names[bad[0]]} at log time "
                f"{log_time}; map other fields or fix the recording",
            )
        self.times.append(log_time)
        self.values.append(vec)

    def _joints(self, msg, path, value, log_time, bag_file):
        value = list(value)
        msg_names = list(msg.name)
        if len(value) != len(msg_names):
            raise EnvError(
                "bad_field",
                f"{bag_file}: topic {self.topic} has {len(value)} {path} values for {len(msg_names)} joint names at log time "
                f"{log_time}; map another field",
            )
        if self.joints is not None:
            want = self.joints
        else:
            if self._first_joints is None:  # no joints listed: the first message's names and order
                self._first_joints = msg_names
            want = self._first_joints
        index = {n: i for i, n in enumerate(msg_names)}
        missing = [j for j in want if j not in index]
        if missing:
            raise EnvError(
                "bad_field",
                f"{bag_file}: topic {self.topic} has no joint {missing[0]!r} at log time {log_time} (mapping [{self.role}] joints "
                f"in {self.where}); its joints: {', '.join(msg_names)}",
            )
        return [value[index[j]] for j in want], list(want)


def to_rgb(msg, type_name: str, topic: str, bag_file: str) -> np.ndarray:
    """A decoded Image / CompressedImage as uint8 [H, W, 3] RGB."""
    if type_name == IMAGE:
        enc = str(msg.encoding).lower()
        if enc not in RAW_ENCODINGS:
            raise EnvError(
                "bad_image",
                f"{bag_file}: topic {topic} has image encoding {msg.encoding!r}; supported: {', '.join(RAW_ENCODINGS)} "
                "(republish as rgb8, e.g. with image_transport or a cv_bridge node)",
            )
        ch = RAW_ENCODINGS[enc]
        h, w, step = int(msg.height), int(msg.width), int(msg.step)
        data = np.frombuffer(bytes(msg.data), dtype=np.uint8)
        if h <= 0 or w <= 0 or step < w * ch or len(data) < h * step:
            raise EnvError(
                "bad_image",
                f"{bag_file}: topic {topic} image {h}x{w} {enc} step {step} has {len(data)} data bytes (needs {h * step})",
            )
        img = data[: h * step].reshape(h, step)[:, : w * ch].reshape(h, w, ch)
        if enc.startswith("bgr"):
            img = img[:, :, [2, 1, 0]]
        elif enc == "mono8":
            img = np.repeat(img, 3, axis=2)
        return np.ascontiguousarray(img[:, :, :3])
    from PIL import Image

    fmt = str(msg.format).lower()
    if "jpeg" not in fmt and "jpg" not in fmt and "png" not in fmt:
        raise EnvError(
            "bad_image", f"{bag_file}: topic {topic} has CompressedImage format {msg.format!r}; supported: jpeg, png"
        )
    try:
        with Image.open(io.BytesIO(bytes(msg.data))) as im:
            return np.asarray(im.convert("RGB"))
    except Exception as exc:  # noqa: BLE001 - a corrupt frame
        raise EnvError("bad_image", f"{bag_file}: topic {topic}: cannot decode a {msg.format} frame ({exc})") from exc


def fit(img: np.ndarray, h: int, w: int) -> np.ndarray:
    """Centre-crop to the aspect ratio h:w, then resize to h x w (Pillow bilinear)."""
    ih, iw = img.shape[:2]
    if (ih, iw) == (h, w):
        return img
    from PIL import Image

    # the largest centred crop of aspect w/h
    if iw * h > ih * w:
        cw, ch = max(1, round(ih * w / h)), ih
    else:
        cw, ch = iw, max(1, round(iw * h / w))
    x0, y0 = (iw - cw) // 2, (ih - ch) // 2
    crop = img[y0 : y0 + ch, x0 : x0 + cw]
    if (ch, cw) == (h, w):
        return np.ascontiguousarray(crop)
    return np.asarray(Image.fromarray(np.ascontiguousarray(crop)).resize((w, h), Image.Resampling.BILINEAR))


# ---------------------------------------------------------------------------------------------
# the reader


class Reader:
    def __init__(self):
        self.files: list[tuple] = []  # (path, stream, reader, summary)
        self.episodes: list[dict] = []
        self.cameras: list[dict] = []
        self.size = (84, 84)
        self.cursor: tuple[int, int] | None = None

    def close(self):
        for _, stream, _, _ in self.files:
            stream.close()
        self.files = []

    def open(self, bags, mapping, size, split_gap=None) -> dict:
        self.close()
        self.size = (int(size[0]), int(size[1]))
        source = mapping.get("source") or "the mapping"
        cams = mapping.get("cameras") or []
        if not cams:
            raise EnvError("bad_request", f"{source}: map at least one camera ([[cameras]]); its frames are the clock")
        primary = [c["name"] for c in cams if c.get("role") == "primary"]
        primary = primary[0] if primary else cams[0]["name"]
        self.cameras = cams
        streams = {}
        for role in ("proprio", "action"):
            if mapping.get(role):
                streams[role] = mapping[role]
        warnings: list[str] = []
        out_bags = []
        self.episodes = []
        self.cursor = None
        for b, bag in enumerate(bags):
            out_bags.append(self._open_bag(b, bag, cams, primary, streams, source, split_gap, warnings))
        return {
            "bags": out_bags,
            "episodes": [{k: v for k, v in e.items() if not k.startswith("_")} for e in self.episodes],
            "warnings": warnings,
            "versions": _versions(),
        }

    def _open_bag(self, b, bag, cams, primary, stream_specs, source, split_gap, warnings) -> dict:
        paths = bag_files(bag)
        first_file = len(self.files)
        types: dict[str, str] = {}
        for p in paths:
            stream, reader, summary = _open_mcap(p)
            self.files.append((p, stream, reader, summary))
            for ch in summary.channels.values():
                sch = summary.schemas.get(ch.schema_id)
                types.setdefault(ch.topic, sch.name if sch is not None else "(no schema)")
        files = list(range(first_file, len(self.files)))
        where = bag if len(paths) == 1 else f"{bag} ({len(paths)} files)"

        def need(topic, what):
            if topic not in types:
                listing = ", ".join(f"{t} ({types[t]})" for t in sorted(types)) or "none"
                raise EnvError(
                    "missing_topic",
                    f"{where}: no topic {topic} ({what} in {source}); the bag's topics: {listing}; fix the topic in the mapping",
                )
            return types[topic]

        for c in cams:
            t = need(c["topic"], f"camera {c['name']}")
            if t not in (IMAGE, COMPRESSED):
                raise EnvError(
                    "bad_type",
                    f"{where}: topic {c['topic']} (camera {c['name']} in {source}) is {t}; cameras need {IMAGE} or {COMPRESSED}",
                )
            c["type"] = t
        streams = {}
        for role, spec in stream_specs.items():
            s = Stream(role, spec, source)
            s.setup(need(s.topic, f"[{role}] topic"))
            streams[role] = s

        # one pass over every mapped message: image log times, low-dim vectors
        cam_times: dict[str, list[tuple[int, int]]] = {c["name"]: [] for c in cams}
        by_topic: dict[str, list] = {}
        for c in cams:
            by_topic.setdefault(c["topic"], []).append(("camera", c))
        for s in streams.values():
            by_topic.setdefault(s.topic, []).append(("stream", s))
        checked: set[str] = set()
        _, DecoderFactory = _libs()
        factory = DecoderFactory()
        for fi in files:
            path, _, reader, _ = self.files[fi]
            decoders = {}
            try:
                # raw records: an image is decoded only to check its encoding (the first per
                # camera); vectors are decoded in full
                for schema, channel, message in reader.iter_messages(topics=list(by_topic), log_time_order=True):
                    dec = decoders.get(channel.id)
                    if dec is None:
                        dec = decoders[channel.id] = factory.decoder_for(channel.message_encoding, schema)
                        if dec is None:
                            raise EnvError(
                                "bad_type",
                                f"{path}: topic {channel.topic} is not CDR with a ros2msg schema "
                                f"(encoding {channel.message_encoding!r}); rosbag2 writes cdr",
                            )
                    for kind, obj in by_topic[channel.topic]:
                        if kind == "camera":
                            cam_times[obj["name"]].append((message.log_time, fi))
                            if obj["name"] not in checked:
                                img = to_rgb(dec(message.data), obj["type"], obj["topic"], path)
                                obj.setdefault("source_shape", list(img.shape[:2]))
                                checked.add(obj["name"])
                        else:
                            obj.extract(dec(message.data), message.log_time, path)
            except EnvError:
                raise
            except Exception as exc:  # noqa: BLE001 - a chunk that cannot be read: a damaged file
                raise EnvError(
                    "truncated",
                    f"{path}: damaged MCAP data ({type(exc).__name__}: {exc}); " + RECOVER.format(file=path),
                ) from exc

        for c in cams:
            if not cam_times[c["name"]]:
                raise EnvError("empty", f"{where}: topic {c['topic']} (camera {c['name']}) has no messages")
        for s in streams.values():
            if not s.times:
                raise EnvError("empty", f"{where}: topic {s.topic} ([{s.role}]) has no messages")

        # duplicates of a log time within a camera: the last one stands (as "latest" would pick)
        keys: dict[str, np.ndarray] = {}
        for name, tl in cam_times.items():
            t = np.asarray([x[0] for x in tl], dtype=np.int64)
            last = np.append(t[1:] != t[:-1], True)
            if not last.all():
                warnings.append(f"{where}: camera {name} has {int((~last).sum())} frames sharing a log time with the next; the last of each is used")
            cam_times[name] = [x for x, keep in zip(tl, last) if keep]
            keys[name] = t[last]
        ptimes = keys[primary]
        # other streams: (times, payload index) for the "latest at or before" rule
        others = {n: keys[n] for n in keys if n != primary}
        low = {r: np.asarray(s.times, dtype=np.int64) for r, s in streams.items()}

        # split into segments by gaps of the primary clock
        cuts = [0]
        if split_gap is not None and len(ptimes) > 1:
            gaps = np.diff(ptimes) > int(round(split_gap * 1e9))
            cuts += [int(i) + 1 for i in np.nonzero(gaps)[0]]
        cuts.append(len(ptimes))
        bag_dt = np.diff(ptimes)
        bag_hz = 1e9 / float(np.median(bag_dt)) if len(bag_dt) else None

        made = 0
        for seg, (a, z) in enumerate(zip(cuts[:-1], cuts[1:])):
            t = ptimes[a:z]
            idx = {}
            first_ok = 0
            for n, times in list(others.items()) + list(low.items()):
                i = np.searchsorted(times, t, side="right") - 1
                idx[n] = i
                have = np.nonzero(i >= 0)[0]
                first_ok = max(first_ok, int(have[0]) if len(have) else len(t))
            dropped = first_ok
            t = t[first_ok:]
            if len(t) == 0:
                warnings.append(
                    f"{where}: segment {seg} ({z - a} frames) ends before every mapped stream has a message; skipped"
                )
                continue
            dt = np.diff(t)
            hz = 1e9 / float(np.median(dt)) if len(dt) else bag_hz
            if hz is None or not math.isfinite(hz) or hz <= 0:
                raise EnvError("empty", f"{where}: only one frame on {primary}; a control rate cannot be measured")
            frames = {primary: cam_times[primary][a + first_ok : z]}
            for n in others:
                frames[n] = [cam_times[n][j] for j in idx[n][first_ok:]]
            ep = {
                "bag": b,
                "segment": seg,
                "steps": int(len(t)),
                "dropped_leading": int(dropped),
                "start_ns": int(t[0]),
                "end_ns": int(t[-1]),
                "control_hz": round(hz, 3),
                "_frames": frames,
                "_low": {r: np.stack([streams[r].values[j] for j in idx[r][first_ok:]]) for r in streams},
            }
            self.episodes.append(ep)
            made += 1
        if made == 0:
            raise EnvError(
                "empty",
                f"{where}: no frame of {primary} comes after a first message of every mapped stream; "
                "check the mapping's topics or record them together",
            )
        return {
            "path": os.path.abspath(bag),
            "files": [os.path.abspath(p) for p in paths],
            "topics": {t: types[t] for t in sorted(types)},
            "primary": primary,
            "frames": int(len(ptimes)),
            "cameras": [
                {"name": c["name"], "topic": c["topic"], "type": c["type"], "source_shape": c.get("source_shape")}
                for c in cams
            ],
            "names": {r: s.names for r, s in streams.items()},
        }

    def start(self, index: int) -> dict:
        if not (0 <= index < len(self.episodes)):
            raise EnvError("bad_request", f"episode {index} does not exist ({len(self.episodes)} opened)")
        self.cursor = (index, 0)
        return {"index": index, "steps": self.episodes[index]["steps"]}

    def next(self, max_steps: int):
        if self.cursor is None:
            raise EnvError("bad_request", "'next' before 'start'")
        index, pos = self.cursor
        steps = self.episodes[index]["steps"]
        stop = min(steps, pos + max(1, int(max_steps)))
        if pos >= steps:
            return {"n": 0, "done": True}, {}
        header, blobs = self.episode(index, pos, stop)
        self.cursor = (index, stop)
        return {"n": stop - pos, "done": stop == steps}, blobs

    def episode(self, index: int, start: int, stop: int):
        if not (0 <= index < len(self.episodes)):
            raise EnvError("bad_request", f"episode {index} does not exist ({len(self.episodes)} opened)")
        ep = self.episodes[index]
        if not (0 <= start < stop <= ep["steps"]):
            raise EnvError("bad_request", f"steps [{start}, {stop}) outside episode {index} ({ep['steps']} steps)")
        h, w = self.size
        if (stop - start) * len(self.cameras) * h * w * 3 > MAX_REPLY_BYTES:
            raise EnvError("bad_request", f"steps [{start}, {stop}) exceed {MAX_REPLY_BYTES} bytes; ask for fewer")
        blobs = {}
        for c in self.cameras:
            keys = ep["_frames"][c["name"]][start:stop]
            imgs = self._frames(c, keys)
            blobs[f"image/{c['name']}"] = np.stack([imgs[k] for k in keys])
        for role, arr in ep["_low"].items():
            blobs[role] = np.ascontiguousarray(arr[start:stop])
        return {"index": index, "start": start, "stop": stop}, blobs

    def _frames(self, cam, keys) -> dict:
        """(log time, file) -> fitted RGB frame, for the distinct keys asked for."""
        h, w = self.size
        out = {}
        by_file: dict[int, set] = {}
        for t, fi in keys:
            by_file.setdefault(fi, set()).add(t)
        for fi, times in by_file.items():
            path, _, reader, _ = self.files[fi]
            lo, hi = min(times), max(times)
            try:
                for _s, _c, message, decoded in reader.iter_decoded_messages(
                    topics=[cam["topic"]], starting_at=lo, ending_before=hi + 1, log_time_order=True
                ):
                    if message.log_time in times:  # a later duplicate overwrites: the last one stands
                        out[(message.log_time, fi)] = fit(to_rgb(decoded, cam["type"], cam["topic"], path), h, w)
            except EnvError:
                raise
            except Exception as exc:  # noqa: BLE001
                raise EnvError("truncated", f"{path}: damaged MCAP data ({type(exc).__name__}: {exc}); " + RECOVER.format(file=path)) from exc
            missing = [t for t in times if (t, fi) not in out]
            if missing:
                raise EnvError("bad_request", f"{path}: topic {cam['topic']} has no message at log time {missing[0]} any more")
        return out


def main(argv=None) -> int:
    from .server import _claim_stdout, serve

    out = _claim_stdout()
    inp = os.fdopen(sys.stdin.fileno(), "rb", buffering=0, closefd=False)
    args = sys.argv[1:] if argv is None else argv
    if args:
        print("usage: python -m heetr_env.rosbag (then framed requests on stdin)", file=sys.stderr)
        return 2
    reader = Reader()

    from . import PROTOCOL_VERSION, __version__

    def handle(header: dict, _blobs: dict):
        op = header.get("op")
        if op == "hello":
            _libs()
            return {
                "protocol": PROTOCOL_VERSION,
                "server": __version__,
                "python": sys.version.split()[0],
                "versions": {**_versions(), "heetr_env": __version__},
            }, {}
        if op == "open":
            bags, mapping, size = header.get("bags"), header.get("mapping"), header.get("size")
            if not isinstance(bags, list) or not bags or not all(isinstance(b, str) for b in bags):
                raise EnvError("bad_request", "'bags' must be a non-empty list of paths")
            if not isinstance(mapping, dict):
                raise EnvError("bad_request", "'mapping' must be an object")
            if not (isinstance(size, list) and len(size) == 2 and all(isinstance(x, int) and x > 0 for x in size)):
                raise EnvError("bad_request", "'size' must be [height, width]")
            gap = header.get("split_gap")
            if gap is not None and (not isinstance(gap, (int, float)) or gap <= 0):
                raise EnvError("bad_request", "'split_gap' must be null or a positive number of seconds")
            return reader.open(bags, mapping, size, gap), {}
        if op == "episode":
            try:
                index, start, stop = int(header["index"]), int(header["start"]), int(header["stop"])
            except (KeyError, TypeError, ValueError) as exc:
                raise EnvError("bad_request", f"'episode' needs index, start, stop: {exc}") from exc
            return reader.episode(index, start, stop)
        if op == "start":
            try:
                return reader.start(int(header["index"])), {}
            except (KeyError, TypeError, ValueError) as exc:
                raise EnvError("bad_request", f"'start' needs index: {exc}") from exc
        if op == "next":
            m = header.get("max")
            if isinstance(m, bool) or not isinstance(m, int) or m < 1:
                raise EnvError("bad_request", "'next' needs max, a positive integer")
            return reader.next(m)
        if op == "close":
            reader.close()
            return {}, {}
        raise EnvError("bad_request", f"unknown op {op!r}")

    try:
        return serve(inp, out, handle)
    finally:
        reader.close()


if __name__ == "__main__":
    sys.exit(main())
