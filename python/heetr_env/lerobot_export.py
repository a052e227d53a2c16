"""`python -m heetr_env.lerobot_export`: writes a LeRobot v3.0 dataset from frames and vectors
that `heetr export lerobot` (Rust, the one reader of HEETR episodes) sends over the env
protocol's framing (heetr_env.protocol, heetr_env.server.serve). pyarrow writes the parquet
files, PyAV the videos; LeRobot itself is not needed.

  hello       {}                                  -> {protocol, server, python, versions}
  create      {root, fps, robot_type, codec, crf, cameras: [{name, height, width}],
               state: [name] | null, action: [name] | null}
  episode     {index, task, length}               starts an episode
  frames      {} + blobs "image/<camera>" u8 [n, H, W, 3], "state" f32 [n, D], "action" f32 [n, A]
  end_episode {}                                  -> {frames}
  finish      {}                                  -> {episodes, frames, tasks, files: [path]}
  close       {}

Layout written (checked against lerobot 0.4.4, `lerobot/datasets/utils.py` constants
DEFAULT_DATA_PATH, DEFAULT_VIDEO_PATH, DEFAULT_EPISODES_PATH, DEFAULT_TASKS_PATH, INFO_PATH,
STATS_PATH, and a dataset its own writer made, data/fixtures/lerobot/v30):
  meta/info.json                         codebase_version v3.0, fps, features, paths, totals
  meta/tasks.parquet                     task_index, indexed by the task string (pandas layout)
  meta/episodes/chunk-000/file-000.parquet  one row per episode: episode_index, tasks, length,
                                         data/{chunk,file}_index, dataset_{from,to}_index,
                                         videos/<key>/{chunk_index, file_index, from_timestamp,
                                         to_timestamp}, stats/<feature>/<stat>,
                                         meta/episodes/{chunk,file}_index
  meta/stats.json                        per feature: min, max, mean, std, count, q01 .. q99
  data/chunk-000/file-000.parquet        one row per frame
  videos/<key>/chunk-000/file-000.mp4    one video per camera, the episodes back to back
Every episode goes into the first data and video file (LeRobot starts a new file past 100 MB of
data or 200 MB of video; its loader reads either).

Encoding as LeRobot's encode_video_frames: yuv420p, GOP 2, crf 30 by default, libsvtav1 preset 12
(codec av1), or libx264 (h264) / libx265 (hevc).
"""

from __future__ import annotations

import json
import os
import sys
from fractions import Fraction

import numpy as np

from .suites import EnvError

PINS = "pyarrow==25.0.1 av==18.1.1"
CODECS = {"av1": "libsvtav1", "h264": "libx264", "hevc": "libx265"}
QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)
CHUNK_FILE = "chunk-000/file-000"


def _libs():
    try:
        import av
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError as exc:
        raise EnvError(
            "import_error",
            f"pyarrow / av are not installed in {sys.executable} ({exc}); install them with "
            f"`{sys.executable} -m pip install {PINS}` (the pins in python/requirements.txt)",
        ) from exc
    return av, pa, pq


def vector_stats(x: np.ndarray) -> dict:
    """LeRobot's stats of a [N, D] (or [N]) array: min, max, mean, std, count, q01..q99."""
    x = np.asarray(x, dtype=np.float64)
    if x.ndim == 1:
        x = x[:, None]
    out = {
        "min": x.min(axis=0).tolist(),
        "max": x.max(axis=0).tolist(),
        "mean": x.mean(axis=0).tolist(),
        "std": x.std(axis=0).tolist(),
        "count": [int(x.shape[0])],
    }
    for q in QUANTILES:
        out[f"q{int(round(q * 100)):02d}"] = np.quantile(x, q, axis=0).tolist()
    return out


class ImageMoments:
    """Per-channel min, max, sum, sum of squares and the 256-bin histogram of frames, for stats
    in [0, 1] (LeRobot's image stats are per channel, shaped (3, 1, 1)). Pixels are uint8, so the
    histogram gives the quantiles exactly (the lowest value whose cumulative share reaches q)."""

    def __init__(self):
        self.n = 0
        self.pixels = 0
        self.sum = np.zeros(3)
        self.sq = np.zeros(3)
        self.min = np.full(3, np.inf)
        self.max = np.full(3, -np.inf)
        self.hist = np.zeros((3, 256), dtype=np.int64)

    def add(self, frames: np.ndarray) -> None:
        f = frames.reshape(-1, 3).astype(np.float64) / 255.0
        self.n += frames.shape[0]
        self.pixels += f.shape[0]
        self.sum += f.sum(axis=0)
        self.sq += (f * f).sum(axis=0)
        self.min = np.minimum(self.min, f.min(axis=0))
        self.max = np.maximum(self.max, f.max(axis=0))
        flat = frames.reshape(-1, 3)
        for ch in range(3):
            self.hist[ch] += np.bincount(flat[:, ch], minlength=256)

    def merge(self, o: "ImageMoments") -> None:
        self.n += o.n
        self.pixels += o.pixels
        self.sum += o.sum
        self.sq += o.sq
        self.min = np.minimum(self.min, o.min)
        self.max = np.maximum(self.max, o.max)
        self.hist += o.hist

    def stats(self) -> dict:
        mean = self.sum / max(self.pixels, 1)
        std = np.sqrt(np.maximum(self.sq / max(self.pixels, 1) - mean * mean, 0.0))
        shape = lambda v: [[[float(c)]] for c in v]  # noqa: E731
        out = {"min": shape(self.min), "max": shape(self.max), "mean": shape(mean), "std": shape(std), "count": [self.n]}
        cdf = np.cumsum(self.hist, axis=1)
        for q in QUANTILES:
            v = [int(np.searchsorted(cdf[ch], q * cdf[ch, -1])) / 255.0 for ch in range(3)]
            out[f"q{int(round(q * 100)):02d}"] = shape(v)
        return out


class Writer:
    def __init__(self):
        self.root = None

    def create(self, root, fps, robot_type, codec, crf, cameras, state, action) -> dict:
        av, _, _ = _libs()
        if codec not in CODECS:
            raise EnvError("bad_request", f"codec {codec!r}: use one of {', '.join(CODECS)}")
        if os.path.exists(os.path.join(root, "meta", "info.json")):
            raise EnvError("bad_request", f"{root} already holds a dataset")
        self.root, self.fps, self.robot_type, self.codec = root, fps, robot_type, codec
        self.cameras = cameras
        self.state, self.action = state, action
        for c in cameras:
            if c["height"] % 2 or c["width"] % 2:
                raise EnvError(
                    "bad_input",
                    f"camera {c['name']} is {c['height']}x{c['width']}; yuv420p video needs an even height and width",
                )
        os.makedirs(os.path.join(root, "meta", "episodes", "chunk-000"), exist_ok=True)
        os.makedirs(os.path.join(root, "data", "chunk-000"), exist_ok=True)
        rate = Fraction(fps).limit_denominator(1001) if not float(fps).is_integer() else int(fps)
        self.videos = {}
        for c in cameras:
            key = f"observation.images.{c['name']}"
            d = os.path.join(root, "videos", key, "chunk-000")
            os.makedirs(d, exist_ok=True)
            path = os.path.join(d, "file-000.mp4")
            out = av.open(path, "w")
            options = {"g": "2", "crf": str(crf)}
            if codec == "av1":
                options["preset"] = "12"
            stream = out.add_stream(CODECS[codec], rate, options=options)
            stream.pix_fmt = "yuv420p"
            stream.width, stream.height = c["width"], c["height"]
            self.videos[c["name"]] = (key, path, out, stream)
        self.rows = {"state": [], "action": [], "episode_index": [], "frame_index": [], "task_index": []}
        self.tasks: dict[str, int] = {}
        self.episodes: list[dict] = []
        self.total = 0
        self.current = None
        self.image_moments = {c["name"]: ImageMoments() for c in cameras}
        return {"root": root}

    def episode(self, index, task, length) -> dict:
        if self.current is not None:
            raise EnvError("bad_request", "episode before end_episode")
        if index != len(self.episodes):
            raise EnvError("bad_request", f"episode {index} out of order (expected {len(self.episodes)})")
        ti = self.tasks.setdefault(task, len(self.tasks))
        self.current = {
            "index": index, "task": task, "task_index": ti, "length": length, "got": 0,
            "start": self.total, "moments": {c["name"]: ImageMoments() for c in self.cameras},
        }
        return {}

    def frames(self, blobs) -> dict:
        av, _, _ = _libs()
        e = self.current
        if e is None:
            raise EnvError("bad_request", "frames before episode")
        n = None
        for c in self.cameras:
            img = blobs.get(f"image/{c['name']}")
            want = (c["height"], c["width"], 3)
            if img is None or img.dtype != np.uint8 or img.ndim != 4 or img.shape[1:] != want:
                raise EnvError("bad_request", f"frames needs image/{c['name']} u8 [n, {want[0]}, {want[1]}, 3]")
            if n is None:
                n = img.shape[0]
            elif img.shape[0] != n:
                raise EnvError("bad_request", "cameras with different frame counts")
            key, _, out, stream = self.videos[c["name"]]
            for k in range(n):
                frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(img[k]), format="rgb24")
                frame.pts = self.total + k
                for packet in stream.encode(frame):
                    out.mux(packet)
            e["moments"][c["name"]].add(img)
        for name, names in (("state", self.state), ("action", self.action)):
            if names is None:
                continue
            v = blobs.get(name)
            if v is None or v.dtype != np.float32 or v.shape != (n, len(names)):
                raise EnvError("bad_request", f"frames needs {name} f32 [{n}, {len(names)}]")
            self.rows[name].append(v.copy())
        self.rows["episode_index"].append(np.full(n, e["index"], dtype=np.int64))
        self.rows["frame_index"].append(np.arange(e["got"], e["got"] + n, dtype=np.int64))
        self.rows["task_index"].append(np.full(n, e["task_index"], dtype=np.int64))
        e["got"] += n
        self.total += n
        return {"frames": e["got"]}

    def end_episode(self) -> dict:
        e = self.current
        if e is None:
            raise EnvError("bad_request", "end_episode before episode")
        if e["got"] != e["length"]:
            raise EnvError("bad_request", f"episode {e['index']}: {e['got']} frames sent, {e['length']} announced")
        for name, m in e["moments"].items():
            self.image_moments[name].merge(m)
        self.episodes.append(e)
        self.current = None
        return {"frames": e["got"]}

    def finish(self) -> dict:
        _, pa, pq = _libs()
        if self.current is not None:
            raise EnvError("bad_request", "finish inside an episode")
        if not self.episodes:
            raise EnvError("bad_request", "no episodes")
        for _, _, out, stream in self.videos.values():
            for packet in stream.encode():
                out.mux(packet)
            out.close()
        fps = self.fps
        cat = {k: (np.concatenate(v) if v else None) for k, v in self.rows.items()}
        index = np.arange(self.total, dtype=np.int64)
        timestamp = (cat["frame_index"] / fps).astype(np.float32)

        # data/chunk-000/file-000.parquet
        cols, names = [], []
        for key, name in (("observation.state", "state"), ("action", "action")):
            if cat[name] is not None:
                d = cat[name].shape[1]
                flat = pa.array(cat[name].reshape(-1), type=pa.float32())
                cols.append(pa.FixedSizeListArray.from_arrays(flat, d))
                names.append(key)
        for key, arr, typ in (
            ("timestamp", timestamp, pa.float32()),
            ("frame_index", cat["frame_index"], pa.int64()),
            ("episode_index", cat["episode_index"], pa.int64()),
            ("index", index, pa.int64()),
            ("task_index", cat["task_index"], pa.int64()),
        ):
            cols.append(pa.array(arr, type=typ))
            names.append(key)
        data_path = os.path.join(self.root, "data", f"{CHUNK_FILE}.parquet")
        pq.write_table(pa.Table.from_arrays(cols, names=names), data_path)

        # per-feature arrays for the stats
        low = {"timestamp": timestamp, "frame_index": cat["frame_index"], "episode_index": cat["episode_index"],
               "index": index, "task_index": cat["task_index"]}
        if cat["state"] is not None:
            low["observation.state"] = cat["state"]
        if cat["action"] is not None:
            low["action"] = cat["action"]

        # meta/episodes/chunk-000/file-000.parquet
        ep_rows = []
        for e in self.episodes:
            a, z = e["start"], e["start"] + e["length"]
            row = {
                "episode_index": e["index"], "tasks": [e["task"]], "length": e["length"],
                "data/chunk_index": 0, "data/file_index": 0, "dataset_from_index": a, "dataset_to_index": z,
            }
            for c in self.cameras:
                key = f"observation.images.{c['name']}"
                row[f"videos/{key}/chunk_index"] = 0
                row[f"videos/{key}/file_index"] = 0
                row[f"videos/{key}/from_timestamp"] = a / fps
                row[f"videos/{key}/to_timestamp"] = z / fps
            for c in self.cameras:
                for s, v in e["moments"][c["name"]].stats().items():
                    row[f"stats/observation.images.{c['name']}/{s}"] = v
            for k, arr in low.items():
                for s, v in vector_stats(arr[a:z]).items():
                    row[f"stats/{k}/{s}"] = v
            row["meta/episodes/chunk_index"] = 0
            row["meta/episodes/file_index"] = 0
            ep_rows.append(row)
        ep_path = os.path.join(self.root, "meta", "episodes", f"{CHUNK_FILE}.parquet")
        pq.write_table(pa.Table.from_pylist(ep_rows), ep_path)

        # meta/tasks.parquet: a pandas frame indexed by the task string, as LeRobot's write_tasks
        tasks = sorted(self.tasks.items(), key=lambda kv: kv[1])
        t = pa.table({
            "task_index": pa.array([i for _, i in tasks], type=pa.int64()),
            "__index_level_0__": pa.array([s for s, _ in tasks], type=pa.string()),
        })
        pandas_meta = {
            "index_columns": ["__index_level_0__"],
            "column_indexes": [{"name": None, "field_name": None, "pandas_type": "unicode", "numpy_type": "object",
                                "metadata": {"encoding": "UTF-8"}}],
            "columns": [
                {"name": "task_index", "field_name": "task_index", "pandas_type": "int64", "numpy_type": "int64", "metadata": None},
                {"name": None, "field_name": "__index_level_0__", "pandas_type": "unicode", "numpy_type": "object", "metadata": None},
            ],
            "attributes": {},
            "creator": {"library": "pyarrow", "version": pa.__version__},
            "pandas_version": "2.2.3",
        }
        t = t.replace_schema_metadata({b"pandas": json.dumps(pandas_meta).encode()})
        tasks_path = os.path.join(self.root, "meta", "tasks.parquet")
        pq.write_table(t, tasks_path)

        # meta/stats.json
        stats = {k: vector_stats(v) for k, v in low.items()}
        for c in self.cameras:
            stats[f"observation.images.{c['name']}"] = self.image_moments[c["name"]].stats()
        with open(os.path.join(self.root, "meta", "stats.json"), "w") as f:
            json.dump(stats, f, indent=4)

        # meta/info.json
        features = {}
        for c in self.cameras:
            features[f"observation.images.{c['name']}"] = {
                "dtype": "video",
                "shape": [c["height"], c["width"], 3],
                "names": ["height", "width", "channels"],
                "info": {
                    "video.height": c["height"], "video.width": c["width"], "video.codec": self.codec,
                    "video.pix_fmt": "yuv420p", "video.is_depth_map": False, "video.fps": fps,
                    "video.channels": 3, "has_audio": False,
                },
            }
        if self.state is not None:
            features["observation.state"] = {"dtype": "float32", "shape": [len(self.state)], "names": self.state}
        if self.action is not None:
            features["action"] = {"dtype": "float32", "shape": [len(self.action)], "names": self.action}
        for k, dt in (("timestamp", "float32"), ("frame_index", "int64"), ("episode_index", "int64"),
                      ("index", "int64"), ("task_index", "int64")):
            features[k] = {"dtype": dt, "shape": [1], "names": None}
        info = {
            "codebase_version": "v3.0",
            "robot_type": self.robot_type,
            "total_episodes": len(self.episodes),
            "total_frames": self.total,
            "total_tasks": len(self.tasks),
            "chunks_size": 1000,
            "data_files_size_in_mb": 100,
            "video_files_size_in_mb": 200,
            "fps": fps,
            "splits": {"train": f"0:{len(self.episodes)}"},
            "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
            "video_path": "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4" if self.cameras else None,
            "features": features,
        }
        with open(os.path.join(self.root, "meta", "info.json"), "w") as f:
            json.dump(info, f, indent=4)
        files = [data_path, ep_path, tasks_path] + [v[1] for v in self.videos.values()]
        return {"episodes": len(self.episodes), "frames": self.total, "tasks": len(self.tasks), "files": files}

    def close(self) -> None:
        for _, _, out, _ in getattr(self, "videos", {}).values():
            try:
                out.close()
            except Exception:  # noqa: BLE001 - already closed
                pass


def main(argv=None) -> int:
    from .server import _claim_stdout, serve

    out = _claim_stdout()
    inp = os.fdopen(sys.stdin.fileno(), "rb", buffering=0, closefd=False)
    writer = Writer()

    from . import PROTOCOL_VERSION, __version__

    def versions():
        av, pa, _ = _libs()
        return {"pyarrow": pa.__version__, "av": av.__version__, "numpy": np.__version__}

    def handle(header: dict, blobs: dict):
        op = header.get("op")
        try:
            if op == "hello":
                return {"protocol": PROTOCOL_VERSION, "server": __version__, "python": sys.version.split()[0],
                        "versions": {**versions(), "heetr_env": __version__}}, {}
            if op == "create":
                h = header
                r = writer.create(str(h["root"]), h["fps"], h.get("robot_type"), str(h.get("codec", "av1")),
                                  int(h.get("crf", 30)), list(h["cameras"]), h.get("state"), h.get("action"))
                return {**r, "versions": versions()}, {}
            if op == "episode":
                return writer.episode(int(header["index"]), str(header["task"]), int(header["length"])), {}
            if op == "frames":
                return writer.frames(blobs), {}
            if op == "end_episode":
                return writer.end_episode(), {}
            if op == "finish":
                return writer.finish(), {}
        except (KeyError, TypeError, ValueError) as exc:
            raise EnvError("bad_request", f"{op}: {type(exc).__name__}: {exc}") from exc
        if op == "close":
            writer.close()
            return {}, {}
        raise EnvError("bad_request", f"unknown op {op!r}")

    try:
        return serve(inp, out, handle)
    finally:
        writer.close()


if __name__ == "__main__":
    sys.exit(main())
