"""`python -m heetr_env.lerobot DIR`: a local LeRobot dataset behind the env protocol, for
`heetr import lerobot`. Reads codebase v2.0/v2.1 (one parquet and one video file per episode) and
v3.0 (many episodes per file, located through meta/episodes/*.parquet) with pyarrow and PyAV
(heetr_env.decode), without the lerobot package.

  hello  {}                                     -> {protocol, server, python, versions}
  open   {height, width, cameras?: [name] | null, state?: key | null, action?: key | null,
          max_episodes?: int | null}
         -> {version, fps, robot_type, cameras, proprio_names, action_names, episodes, mapped,
             dropped, warnings}; every file the selected episodes need is checked to exist first
  start  {episode}                              -> {episode, steps}: read its parquet rows
  next   {max}                                  -> {n, done}, blobs "image/<camera>" u8
            [n, H, W, 3] (resized to cover H x W, centre-cropped), "proprio" and "action" f64
            [n, D] when mapped
  close  {}

Cameras are the `dtype: video` features (frames in the video files) and the `dtype: image` ones
(each frame an encoded image inside the parquet rows, as LeRobot's writer embeds them: a struct
{bytes, path} holding PNG bytes; JPEG and the other formats Pillow reads work too; a row with no
bytes is read from `path`, relative to the dataset root).

Layouts (LeRobot's src/lerobot/datasets/utils.py, lerobot 0.3.3 and 0.4.4): meta/info.json holds
`codebase_version`, `fps`, `features` ({key: {dtype, shape, names}}), `data_path` and
`video_path` templates. v2.x: meta/episodes.jsonl ({episode_index, tasks, length}),
meta/tasks.jsonl, `data_path` = data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet
with episode_chunk = episode_index // chunks_size; each episode's video starts at t = 0. v3.0:
meta/episodes/chunk-*/file-*.parquet rows carry `data/chunk_index`, `data/file_index`,
`videos/<key>/{chunk_index, file_index, from_timestamp, to_timestamp}`; the frame of step t of an
episode is at from_timestamp + timestamp[t] in its video file.

Errors are replies of kind `not_found`, `bad_layout`, `missing_file`, `unknown_field`,
`bad_field`, `bad_video` or `import_error`, with a message that names the file and the fix.
"""

from __future__ import annotations

import glob
import json
import os
import re
import sys

import numpy as np

from . import decode
from .suites import EnvError

PYARROW_PIN = "pyarrow==25.0.1"
PILLOW_PIN = "pillow==13.0.0"
CAMERA_PREFIX = "observation.images."
STATE_KEY = "observation.state"
ACTION_KEY = "action"
# LeRobot's per-frame bookkeeping columns: implied by an episode's order in HEETR.
INDEX_KEYS = ("timestamp", "frame_index", "episode_index", "index", "task_index")
VERSIONS = ("v2.0", "v2.1", "v3.0")
MAX_REPLY_BYTES = 256 << 20


def _pa():
    try:
        import pyarrow
        import pyarrow.compute as pc
        import pyarrow.parquet as pq
    except ImportError as exc:
        raise EnvError(
            "import_error",
            f"pyarrow is not installed in {sys.executable} ({exc}); install it with "
            f"`{sys.executable} -m pip install {PYARROW_PIN}` (the pin in python/requirements.txt)",
        ) from exc
    return pyarrow, pc, pq


def _pil():
    try:
        from PIL import Image
    except ImportError as exc:
        raise EnvError(
            "import_error",
            f"Pillow is not installed in {sys.executable} ({exc}); dtype image features need it: "
            f"`{sys.executable} -m pip install {PILLOW_PIN}` (the pin in python/requirements.txt)",
        ) from exc
    return Image


def camera_name(key: str) -> str:
    return key[len(CAMERA_PREFIX):] if key.startswith(CAMERA_PREFIX) else key


def _safe(s: str) -> str:
    """A name HEETR's episode format accepts: letters, digits, `_`, `-`."""
    return re.sub(r"[^A-Za-z0-9_-]", "_", s) or "_"


def _names(feature: dict, key: str, dim: int) -> list[str]:
    """A vector feature's names: a list, or LeRobot's {"motors": [...]} / {"axes": [...]}."""
    names = feature.get("names")
    if isinstance(names, dict):
        flat = [n for v in names.values() if isinstance(v, list) for n in v]
        names = flat
    if isinstance(names, list) and len(names) == dim and all(isinstance(n, str) for n in names):
        return [n.replace(",", "_").strip() or f"{i}" for i, n in enumerate(names)]
    base = key.split(".")[-1]
    return [f"{base}_{i}" for i in range(dim)]


class Dataset:
    def __init__(self, root: str):
        self.root = root
        self.info = None
        self.episodes: dict[int, dict] = {}
        self.cameras: list[dict] = []
        self.state = None
        self.action = None
        self.size = None
        self._table = (None, None)  # (path, table) of the last data file read
        self.cur = None

    # ---- helpers -------------------------------------------------------------------------
    def _pil_version(self) -> dict:
        if not any(c["kind"] == "image" for c in self.cameras):
            return {}
        import PIL

        return {"pillow": PIL.__version__}

    def _video_cameras(self) -> list[dict]:
        return [c for c in self.cameras if c["kind"] == "video"]

    def _p(self, rel: str) -> str:
        return os.path.join(self.root, rel)

    def _missing(self, rel: str, what: str) -> EnvError:
        return EnvError(
            "missing_file",
            f"{self._p(rel)}: missing ({what}); the dataset is incomplete: restore the file or download "
            f"the dataset again (e.g. `huggingface-cli download --repo-type dataset REPO_ID --local-dir {self.root}`)",
        )

    def _read_parquet(self, rel: str, columns=None):
        _, _, pq = _pa()
        path = self._p(rel)
        if not os.path.exists(path):
            raise self._missing(rel, "a parquet file the dataset's metadata lists")
        try:
            return pq.read_table(path, columns=columns)
        except Exception as exc:  # noqa: BLE001 - pyarrow raises several types for bad files
            raise EnvError("bad_field", f"{path}: not a readable parquet file ({exc}); restore it") from exc

    # ---- open ----------------------------------------------------------------------------
    def open(self, height, width, cameras=None, state=None, action=None, max_episodes=None) -> dict:
        pa, pc, _ = _pa()
        root = self.root
        if not os.path.isdir(root):
            raise EnvError("not_found", f"{root}: no such directory; pass the root of a local LeRobot dataset (it holds meta/info.json)")
        info_path = self._p("meta/info.json")
        if not os.path.exists(info_path):
            raise EnvError(
                "bad_layout",
                f"{info_path}: missing: {root} is not a LeRobot dataset root (meta/info.json, data/, videos/); "
                "download one with `huggingface-cli download --repo-type dataset REPO_ID --local-dir DIR`",
            )
        try:
            info = json.load(open(info_path))
        except ValueError as exc:
            raise EnvError("bad_layout", f"{info_path}: not JSON ({exc})") from exc
        version = info.get("codebase_version")
        if version not in VERSIONS:
            raise EnvError(
                "bad_layout",
                f"{info_path}: codebase_version {version!r} is not one this importer reads ({', '.join(VERSIONS)}); "
                "convert it with LeRobot's conversion scripts (lerobot/datasets/v30/convert_dataset_v21_to_v30.py)",
            )
        self.info = info
        fps = float(info.get("fps") or 0)
        if fps <= 0:
            raise EnvError("bad_field", f"{info_path}: fps is {info.get('fps')!r}; a LeRobot dataset states a positive fps")
        feats = info.get("features") or {}
        warnings = []
        camera_keys = [k for k, f in feats.items() if f.get("dtype") in ("video", "image")]

        def unknown(flag, key, kinds):
            have = [k for k, f in feats.items() if f.get("dtype") in kinds] if kinds else list(feats)
            return EnvError(
                "unknown_field",
                f"{info_path}: no feature {key!r} for {flag} (features of that kind: {', '.join(have) or 'none'}); "
                f"pass {flag} with one of them",
            )

        if cameras is None:
            keys = camera_keys
        else:
            keys = []
            for c in cameras:
                k = c if c in feats else CAMERA_PREFIX + c
                if k not in camera_keys:
                    raise unknown("--cameras", c, ("video", "image"))
                keys.append(k)
        self.cameras = []
        for k in keys:
            name = _safe(camera_name(k))
            shape = feats[k].get("shape") or [0, 0, 3]
            vinfo = feats[k].get("info") or feats[k].get("video_info") or {}
            self.cameras.append({
                "key": k, "name": name, "height": int(height), "width": int(width),
                "src_height": int(shape[0]), "src_width": int(shape[1]),
                "codec": vinfo.get("video.codec"), "kind": feats[k]["dtype"],
            })
        if any(c["kind"] == "image" for c in self.cameras):
            _pil()
        if len({c["name"] for c in self.cameras}) != len(self.cameras):
            raise EnvError("bad_field", f"{info_path}: camera names collide after sanitising: {[c['key'] for c in self.cameras]}")

        def vector(flag, key, default):
            if key is None:
                key = default if default in feats else None
                if key is None:
                    return None
            elif key not in feats:
                raise unknown(flag, key, ("float32", "float64"))
            f = feats[key]
            shape = f.get("shape") or []
            if f.get("dtype") not in ("float32", "float64") or len(shape) != 1:
                raise EnvError("bad_field", f"{info_path}: feature {key!r} is {f.get('dtype')} {shape}; {flag} needs a float vector")
            return {"key": key, "dim": int(shape[0]), "names": _names(f, key, int(shape[0]))}

        self.state = vector("--state", state, STATE_KEY)
        self.action = vector("--action", action, ACTION_KEY)
        self.size = (int(height), int(width))

        tasks = self._tasks(version)
        episodes = self._episodes(version, tasks)
        if max_episodes is not None:
            episodes = episodes[: int(max_episodes)]
        # every file the selected episodes need, before anything is written
        for ep in episodes:
            if not os.path.exists(self._p(ep["data_file"])):
                raise self._missing(ep["data_file"], f"episode {ep['index']}'s frames")
            for c in self._video_cameras():
                v = ep["videos"][c["key"]]
                if not os.path.exists(self._p(v["file"])):
                    raise self._missing(v["file"], f"episode {ep['index']}'s {c['key']} video")
        self.episodes = {ep["index"]: ep for ep in episodes}

        what = {"video": "video", "image": "image: encoded frames in the parquet rows"}
        mapped = [
            f"{c['key']} ({what[c['kind']]}, {c['src_height']}x{c['src_width']}) -> /camera/{c['name']}/image "
            f"({height}x{width}, resized to cover, centre-cropped)"
            for c in self.cameras
        ]
        if self.state:
            mapped.append(f"{self.state['key']} ({self.state['dim']}) -> /proprio, names {' '.join(self.state['names'])}")
        if self.action:
            mapped.append(f"{self.action['key']} ({self.action['dim']}) -> /action, names {' '.join(self.action['names'])}")
        mapped.append("the episode's task string (meta/tasks) -> task")
        used = {c["key"] for c in self.cameras} | {v["key"] for v in (self.state, self.action) if v}
        dropped = []
        if not self.state:
            dropped.append(f"no {STATE_KEY} feature: the episodes have no proprio (MD unless actions exist)")
        if not self.action:
            dropped.append(f"no {ACTION_KEY} feature: the episodes have no actions (modally deficient, video loss only)")
        for k, f in feats.items():
            if k in used:
                continue
            if k in INDEX_KEYS:
                dropped.append(f"{k} (LeRobot's bookkeeping: implied by the step order)")
            elif f.get("dtype") in ("video", "image"):
                dropped.append(f"{k} ({f.get('dtype')} not selected by --cameras)")
            elif k.startswith("next.") or k.endswith(("reward", "done", "success")):
                dropped.append(f"{k} (rewards and done flags: HEETR episodes keep none)")
            else:
                dropped.append(f"{k} ({f.get('dtype')} {f.get('shape')}: not a camera, proprio or action; pass --state {k} to use it as proprio)")
        return {
            "root": os.path.abspath(root),
            "version": version,
            "fps": fps,
            "robot_type": info.get("robot_type"),
            "cameras": [{"name": c["name"], "key": c["key"], "height": c["height"], "width": c["width"],
                         "src_height": c["src_height"], "src_width": c["src_width"], "codec": c["codec"]} for c in self.cameras],
            "proprio_key": self.state and self.state["key"],
            "proprio_names": self.state and self.state["names"],
            "action_key": self.action and self.action["key"],
            "action_names": self.action and self.action["names"],
            "episodes": [{"index": e["index"], "steps": e["length"], "task": e["task"], "tasks": e["tasks"]} for e in episodes],
            "total_episodes": int(info.get("total_episodes") or len(episodes)),
            "mapped": mapped,
            "dropped": dropped,
            "warnings": warnings,
            "versions": {**decode.versions(), "pyarrow": pa.__version__, "numpy": np.__version__, **self._pil_version()},
        }

    def _tasks(self, version) -> dict[int, str]:
        if version.startswith("v2"):
            path = self._p("meta/tasks.jsonl")
            if not os.path.exists(path):
                raise self._missing("meta/tasks.jsonl", "the task strings")
            out = {}
            for line in open(path):
                if line.strip():
                    row = json.loads(line)
                    out[int(row["task_index"])] = str(row["task"])
            return out
        t = self._read_parquet("meta/tasks.parquet")
        names = t.column_names
        # LeRobot writes a pandas frame indexed by the task string: column `task` or the index
        task_col = "task" if "task" in names else next((n for n in names if n.startswith("__index_level")), None)
        if task_col is None or "task_index" not in names:
            raise EnvError("bad_layout", f"{self._p('meta/tasks.parquet')}: columns {names}; expected task_index and the task string")
        return {int(i): str(s) for i, s in zip(t.column("task_index").to_pylist(), t.column(task_col).to_pylist())}

    def _episodes(self, version, tasks) -> list[dict]:
        info = self.info
        eps = []
        if version.startswith("v2"):
            path = self._p("meta/episodes.jsonl")
            if not os.path.exists(path):
                raise self._missing("meta/episodes.jsonl", "the episode list")
            chunks = int(info.get("chunks_size") or 1000)
            for line in open(path):
                if not line.strip():
                    continue
                row = json.loads(line)
                i = int(row["episode_index"])
                fmt = {"episode_chunk": i // chunks, "episode_index": i}
                vids = {
                    c["key"]: {"file": info["video_path"].format(video_key=c["key"], **fmt), "from": 0.0}
                    for c in self._video_cameras()
                }
                ts = [str(t) for t in row.get("tasks") or []]
                eps.append({"index": i, "length": int(row["length"]), "tasks": ts,
                            "data_file": info["data_path"].format(**fmt), "videos": vids})
        else:
            files = sorted(glob.glob(self._p("meta/episodes/chunk-*/file-*.parquet")))
            if not files:
                raise self._missing("meta/episodes/chunk-000/file-000.parquet", "the episode list")
            for f in files:
                t = self._read_parquet(os.path.relpath(f, self.root))
                cols = set(t.column_names)
                need = {"episode_index", "length", "data/chunk_index", "data/file_index"}
                for c in self._video_cameras():
                    need |= {f"videos/{c['key']}/{x}" for x in ("chunk_index", "file_index", "from_timestamp")}
                if need - cols:
                    raise EnvError("bad_layout", f"{f}: no column(s) {sorted(need - cols)}; not LeRobot v3.0's episode metadata")
                rows = t.to_pylist()
                for row in rows:
                    i = int(row["episode_index"])
                    data = info["data_path"].format(chunk_index=row["data/chunk_index"], file_index=row["data/file_index"])
                    vids = {}
                    for c in self._video_cameras():
                        k = c["key"]
                        vids[k] = {
                            "file": info["video_path"].format(
                                video_key=k, chunk_index=row[f"videos/{k}/chunk_index"], file_index=row[f"videos/{k}/file_index"]
                            ),
                            "from": float(row[f"videos/{k}/from_timestamp"]),
                        }
                    ts = [str(x) for x in (row.get("tasks") or [])]
                    eps.append({"index": i, "length": int(row["length"]), "tasks": ts, "data_file": data, "videos": vids})
        eps.sort(key=lambda e: e["index"])
        for e in eps:
            if not e["tasks"]:
                e["tasks"] = []
            e["task"] = e["tasks"][0] if e["tasks"] else None
        self._task_names = tasks
        return eps

    # ---- reading -------------------------------------------------------------------------
    def _rows(self, ep) -> dict:
        pa, pc, _ = _pa()
        rel = ep["data_file"]
        path, table = self._table
        if path != rel:
            table = self._read_parquet(rel)
            self._table = (rel, table)
        if "episode_index" in table.column_names:
            rows = table.filter(pc.equal(table.column("episode_index"), ep["index"]))
        else:
            rows = table
        n = rows.num_rows
        where = f"{self._p(rel)} episode {ep['index']}"
        if n != ep["length"]:
            raise EnvError("bad_field", f"{where}: {n} rows, but the episode metadata says {ep['length']} frames; the file is incomplete: restore it")
        out = {}
        if "frame_index" in rows.column_names:
            order = np.argsort(np.asarray(rows.column("frame_index").to_numpy()), kind="stable")
        else:
            order = np.arange(n)
        if "timestamp" not in rows.column_names:
            raise EnvError("bad_field", f"{where}: no timestamp column; LeRobot's frames each carry one")
        out["timestamp"] = np.asarray(rows.column("timestamp").to_numpy(), np.float64)[order]
        for name, spec in (("proprio", self.state), ("action", self.action)):
            if not spec:
                continue
            if spec["key"] not in rows.column_names:
                raise EnvError("unknown_field", f"{where}: no column {spec['key']!r} (meta/info.json lists it); restore the file or map another field")
            col = rows.column(spec["key"]).combine_chunks()
            flat = np.asarray(pc.list_flatten(col).to_numpy(zero_copy_only=False), np.float64)
            if flat.size != n * spec["dim"]:
                raise EnvError("bad_field", f"{where}: column {spec['key']!r} has {flat.size} values for {n} frames x {spec['dim']}")
            arr = flat.reshape(n, spec["dim"])[order]
            bad = np.argwhere(~np.isfinite(arr))
            if len(bad):
                t, j = (int(x) for x in bad[0])
                raise EnvError("bad_field", f"{where}: column {spec['key']!r} has {len(bad)} non-finite value(s), the first at frame {t} dimension {j}")
            out[name] = arr
        for c in self.cameras:
            if c["kind"] != "image":
                continue
            if c["key"] not in rows.column_names:
                raise EnvError("unknown_field", f"{where}: no column {c['key']!r} (meta/info.json lists it as an image feature); restore the file or pass --cameras without it")
            col = rows.column(c["key"]).combine_chunks()
            if not pa.types.is_struct(col.type) or col.type.get_field_index("bytes") < 0:
                raise EnvError("bad_field", f"{where}: column {c['key']!r} is {col.type}; LeRobot stores dtype image features as struct<bytes, path>")
            paths = col.field("path").to_pylist() if col.type.get_field_index("path") >= 0 else [None] * n
            cells = list(zip(col.field("bytes").to_pylist(), paths))
            out[f"image:{c['key']}"] = [cells[i] for i in order]
        if ep["task"] is None and "task_index" in rows.column_names:
            ti = int(rows.column("task_index")[0].as_py())
            ep["task"] = self._task_names.get(ti)
        return out

    def start(self, index: int) -> dict:
        if index not in self.episodes:
            raise EnvError("bad_request", f"episode {index} was not selected by 'open'")
        self.close_episode()
        ep = self.episodes[index]
        rows = self._rows(ep)
        fps = float(self.info["fps"])
        tol = 0.5 / fps
        h, w = self.size
        streams = []
        for c in self.cameras:
            if c["kind"] == "image":
                where = f"{self._p(ep['data_file'])} episode {index} column {c['key']}"
                streams.append((where, c, self._images(where, rows[f"image:{c['key']}"])))
                continue
            v = ep["videos"][c["key"]]
            path = self._p(v["file"])
            times = v["from"] + rows["timestamp"]
            frames = decode.decode(path, start=float(times[0]), end=float(times[-1]))
            streams.append((path, c, decode.nearest(frames, times, tol)))
        self.cur = {"ep": ep, "rows": rows, "pos": 0, "streams": streams}
        return {"episode": index, "steps": ep["length"], "task": ep["task"]}

    def _images(self, where: str, cells):
        """(step, av.VideoFrame) of a dtype image column's cells, in step order: the embedded
        bytes, or the file `path` names when a row holds none."""
        import io

        av = decode._av()
        image_mod = _pil()
        for t, (data, path) in enumerate(cells):
            if data is None:
                full = path if path and os.path.isabs(path) else self._p(path or "")
                if not path or not os.path.isfile(full):
                    raise EnvError(
                        "missing_file",
                        f"{where} frame {t}: no image bytes in the row and no file {full!r} (its path); the dataset is "
                        f"incomplete: download it again",
                    )
                data = open(full, "rb").read()
            try:
                with image_mod.open(io.BytesIO(data)) as im:
                    rgb = np.asarray(im.convert("RGB"))
            except Exception as exc:  # noqa: BLE001 - Pillow raises several types for bad data
                raise EnvError("bad_field", f"{where} frame {t}: not a readable image ({exc}); the file is corrupt: restore it") from exc
            yield t, av.VideoFrame.from_ndarray(np.ascontiguousarray(rgb), format="rgb24")

    def close_episode(self):
        if self.cur:
            for _, _, s in self.cur["streams"]:
                s.close()
        self.cur = None

    def next(self, n: int):
        cur = self.cur
        if cur is None:
            raise EnvError("bad_request", "'next' before 'start'")
        h, w = self.size
        per = max(1, len(self.cameras) * h * w * 3)
        steps = cur["ep"]["length"]
        a = cur["pos"]
        b = min(steps, a + max(1, min(int(n), MAX_REPLY_BYTES // per)))
        blobs = {}
        for path, c, s in cur["streams"]:
            imgs = []
            try:
                for _ in range(b - a):
                    _, frame = next(s)
                    imgs.append(decode.fit(frame, h, w))
            except StopIteration:
                raise EnvError("bad_video", f"{path}: ended after frame {a + len(imgs)} of episode {cur['ep']['index']} ({steps} frames); the video is truncated: restore it") from None
            except LookupError as exc:
                raise EnvError("bad_video", f"{path}: episode {cur['ep']['index']} frame {a + len(imgs)}: {exc}; the video does not match the parquet timestamps") from exc
            except decode.VideoError as exc:
                raise EnvError("bad_video", f"{exc}") from exc
            blobs[f"image/{c['name']}"] = np.stack(imgs) if imgs else np.zeros((0, h, w, 3), np.uint8)
        for name in ("proprio", "action"):
            if name in cur["rows"]:
                blobs[name] = np.ascontiguousarray(cur["rows"][name][a:b])
        cur["pos"] = b
        done = b == steps
        if done:
            self.close_episode()
        return {"n": b - a, "done": done}, blobs


def main(argv=None) -> int:
    from . import PROTOCOL_VERSION, __version__
    from .server import _claim_stdout, serve

    out = _claim_stdout()
    inp = os.fdopen(sys.stdin.fileno(), "rb", buffering=0, closefd=False)
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1:
        print("usage: python -m heetr_env.lerobot DATASET_DIR (then framed requests on stdin)", file=sys.stderr)
        return 2
    ds = Dataset(args[0])

    def handle(header: dict, _blobs: dict):
        op = header.get("op")
        if op == "hello":
            pa, _, _ = _pa()
            return {
                "protocol": PROTOCOL_VERSION,
                "server": __version__,
                "python": sys.version.split()[0],
                "versions": {**decode.versions(), "pyarrow": pa.__version__, "numpy": np.__version__, "heetr_env": __version__},
            }, {}
        if op == "open":
            try:
                h, w = int(header["height"]), int(header["width"])
            except (KeyError, TypeError, ValueError) as exc:
                raise EnvError("bad_request", f"'open' needs height, width: {exc}") from exc
            cams = header.get("cameras")
            if cams is not None and (not isinstance(cams, list) or not all(isinstance(c, str) for c in cams)):
                raise EnvError("bad_request", "'cameras' must be null or a list of names")
            return ds.open(h, w, cams, header.get("state"), header.get("action"), header.get("max_episodes")), {}
        if op == "start":
            try:
                idx = int(header["episode"])
            except (KeyError, TypeError, ValueError) as exc:
                raise EnvError("bad_request", f"'start' needs episode: {exc}") from exc
            return ds.start(idx), {}
        if op == "next":
            return ds.next(int(header.get("max", 64)))
        if op == "close":
            ds.close_episode()
            return {}, {}
        raise EnvError("bad_request", f"unknown op {op!r}")

    try:
        return serve(inp, out, handle)
    finally:
        ds.close_episode()


if __name__ == "__main__":
    sys.exit(main())
