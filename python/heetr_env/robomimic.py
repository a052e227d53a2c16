"""`python -m heetr_env.robomimic FILE`: a robomimic HDF5 dataset behind the env protocol.

`heetr import robomimic` (Rust) starts this module and asks for the dataset demo by demo, in
chunks of steps, so a multi-GB file is never loaded whole. It speaks the env server's framing and
request loop (heetr_env.protocol, heetr_env.server.serve); only the ops differ:

  hello  {}                                              -> {protocol, server, python, versions}
  open   {cameras?: [name] | null, filter_key?: str | null, max_demos?: int | null}
         -> the selected demos (integer-sorted, as robomimic's get_dataset_info.py), their
            cameras, lengths, proprio presence and success, after checking every selected demo
  demo   {name, start, stop, goal?: int}                 -> blobs "image/<camera>" u8 [n, H, W, 3],
            "action" f64 [n, 7], "proprio" f64 [n, 9] (when the demo has all proprio keys),
            "goal/<camera>" u8 [H, W, 3] (next_obs at transition `goal`)
  close  {}

Layout read (ARISE-Initiative/robomimic docs/datasets/overview.md): /data attrs env_args (JSON),
/data/demo_<i>/{actions (N, A), rewards (N,), dones (N,), states, obs/<key> (N, ...),
next_obs/<key>}, /mask/<filter key> = demo names as bytes.

Images are copied as stored: robomimic's EnvRobosuite.get_observation flips robosuite's default
("opengl", bottom row first) renders with `[::-1]` before dataset_states_to_obs.py writes them,
so the file's frames are already upright (docs/IMPORT.md).

Errors are replies with a kind (`not_found`, `not_hdf5`, `bad_layout`, `no_obs`, `bad_field`,
`unknown_camera`, `unknown_filter_key`, `import_error`, `bad_request`) and a message that names
the file, the group or field, and the fix.
"""

from __future__ import annotations

import json
import os
import re
import sys

import numpy as np

from .suites import EnvError

H5PY_PIN = "h5py==3.16.0"
# Proprio = the robosuite suite's 9-d vector (heetr_env.suites.robosuite.proprio_of), same order.
PROPRIO_KEYS = (("robot0_eef_pos", 3), ("robot0_eef_quat", 4), ("robot0_gripper_qpos", 2))
ACTION_DIM = 7
IMAGE_SUFFIX = "_image"
ROBOSUITE_ENV_TYPE = 1  # robomimic.envs.env_base.EnvType.ROBOSUITE_TYPE
DEFAULT_CONTROL_FREQ = 20.0  # robosuite's default control_freq
MAX_REPLY_BYTES = 512 << 20  # half the protocol's 1 GiB body limit
_DEMO = re.compile(r"^demo_(\d+)$")

STATES_TO_OBS = (
    "python robomimic/scripts/dataset_states_to_obs.py --dataset {file} --output_name image.hdf5 "
    "--done_mode 2 --camera_names agentview robot0_eye_in_hand --camera_height 84 --camera_width 84"
)


def _h5py():
    try:
        import h5py
    except ImportError as exc:
        raise EnvError(
            "import_error",
            f"h5py is not installed in {sys.executable} ({exc}); install it with "
            f"`{sys.executable} -m pip install {H5PY_PIN}` (the pin in python/requirements.txt) "
            "or run scripts/setup_python.sh",
        ) from exc
    return h5py


def demo_order(names) -> tuple[list[str], list[str]]:
    """(demo_<i> names sorted by i, the other names). Lexicographic order would put demo_10
    before demo_2; robomimic's get_dataset_info.py sorts by `int(name[5:])`."""
    demos = [n for n in names if _DEMO.match(n)]
    others = [n for n in names if not _DEMO.match(n)]
    return sorted(demos, key=lambda n: int(n[5:])), others


def _decode(name) -> str:
    return name.decode("utf-8") if isinstance(name, (bytes, np.bytes_)) else str(name)


def filter_keys(f) -> dict[str, list[str]]:
    """/mask/<key> -> demo names (decoded utf-8, integer-sorted)."""
    if "mask" not in f:
        return {}
    return {k: demo_order([_decode(x) for x in np.asarray(f["mask"][k][()]).reshape(-1)])[0] for k in f["mask"]}


def _attr_str(v):
    if v is None:
        return None
    return _decode(v)


class Reader:
    """One robomimic file, opened lazily by `open`."""

    def __init__(self, path: str):
        self.path = path
        self.f = None
        self.demos: dict[str, dict] = {}
        self.cameras: list[str] = []

    def close(self) -> None:
        if self.f is not None:
            self.f.close()
            self.f = None

    def _err(self, kind: str, where: str, what: str) -> EnvError:
        return EnvError(kind, f"{self.path}: {where} {what}" if where else f"{self.path}: {what}")

    def open(self, cameras=None, filter_key=None, max_demos=None) -> dict:
        h5py = _h5py()
        path = self.path
        if not os.path.exists(path):
            raise EnvError("not_found", f"{path}: no such file; pass the path of a robomimic .hdf5 dataset")
        if os.path.isdir(path) or not h5py.is_hdf5(path):
            raise EnvError(
                "not_hdf5",
                f"{path}: not an HDF5 file (no HDF5 signature); robomimic datasets are HDF5 files "
                "such as lift/ph/image.hdf5",
            )
        self.close()
        self.f = f = h5py.File(path, "r")
        if "data" not in f or not isinstance(f["data"], h5py.Group):
            raise self._err(
                "bad_layout",
                "",
                f"no /data group (top level holds: {', '.join(f.keys()) or 'nothing'}): not robomimic's "
                "layout, which is /data/demo_<i>/{actions, obs/<key>, ...}",
            )
        data = f["data"]
        all_demos, others = demo_order(data.keys())
        if not all_demos:
            raise self._err(
                "bad_layout",
                "/data",
                f"has no demo_<i> groups (found: {', '.join(others) or 'nothing'}): not robomimic's layout",
            )
        warnings = []
        if others:
            warnings.append(f"ignored /data members that are not demo_<i>: {', '.join(others)}")

        raw_env_args = data.attrs.get("env_args")
        env_args = None
        if raw_env_args is not None:
            try:
                env_args = json.loads(_attr_str(raw_env_args))
            except (ValueError, TypeError) as exc:
                raise self._err("bad_field", "/data attribute env_args", f"is not JSON ({exc})") from exc
            if not isinstance(env_args, dict):
                raise self._err("bad_field", "/data attribute env_args", "is not a JSON object")
        env_args = env_args or {}
        env_kwargs = env_args.get("env_kwargs") or {}
        env_type = env_args.get("env_type", env_args.get("type"))
        if env_type is not None and env_type != ROBOSUITE_ENV_TYPE:
            raise self._err(
                "bad_field",
                "/data attribute env_args.env_type",
                f"is {env_type}, not robosuite ({ROBOSUITE_ENV_TYPE}): only robosuite datasets map onto "
                "HEETR's robosuite suite",
            )

        # The whole file is either with or without observations: check the first demo first so
        # a states-only file gets the one message that says what to do.
        first = data[all_demos[0]]
        if "obs" not in first:
            hint = f"regenerate observations with robomimic's `{STATES_TO_OBS.format(file=path)}` and import image.hdf5"
            if raw_env_args is None and "env" in data.attrs:
                hint = (
                    f"this is robosuite's raw demo.hdf5 (attribute env, no env_args): first run robomimic's "
                    f"`python robomimic/scripts/conversion/convert_robosuite.py --dataset {path}`, then {hint}"
                )
            what = "states and actions only" if "states" in first else "no observations"
            raise self._err("no_obs", f"/data/{all_demos[0]}", f"has no obs/ group ({what}); {hint}")

        masks = filter_keys(f)
        if filter_key is not None:
            if filter_key not in masks:
                raise self._err(
                    "unknown_filter_key",
                    f"/mask/{filter_key}",
                    f"does not exist; the file's filter keys: {', '.join(sorted(masks)) or 'none (no /mask group)'}",
                )
            selected = masks[filter_key]
            missing = [d for d in selected if d not in data]
            if missing:
                raise self._err(
                    "bad_field", f"/mask/{filter_key}", f"lists demos that /data lacks: {', '.join(missing[:5])}"
                )
        else:
            selected = all_demos
        if max_demos is not None:
            selected = selected[: int(max_demos)]

        available = sorted(k[: -len(IMAGE_SUFFIX)] for k in first["obs"].keys() if k.endswith(IMAGE_SUFFIX))
        if cameras is None:
            cameras = available
        else:
            cameras = [c[: -len(IMAGE_SUFFIX)] if c.endswith(IMAGE_SUFFIX) else c for c in cameras]
            for c in cameras:
                if c not in available:
                    raise self._err(
                        "unknown_camera",
                        f"/data/{all_demos[0]}/obs",
                        f"has no camera {c!r} (no {c}{IMAGE_SUFFIX}); cameras in this file: "
                        + (", ".join(available) or "none (a low-dim dataset: regenerate images with "
                           f"`{STATES_TO_OBS.format(file=path)}`)"),
                    )
            if len(set(cameras)) != len(cameras):
                raise EnvError("bad_request", f"camera listed twice in {cameras}")

        reward_shaping = bool(env_kwargs.get("reward_shaping", False))
        reward_scale = env_kwargs.get("reward_scale", 1.0)
        shapes: dict[str, tuple] = {}
        out_demos = []
        self.demos = {}
        out_of_range = 0
        for name in selected:
            info = self._check_demo(data, name, cameras, shapes, reward_shaping, reward_scale, warnings)
            if info is None:
                continue
            if info.pop("out_of_range"):
                out_of_range += 1
            info["filter_keys"] = [k for k, v in masks.items() if name in v]
            self.demos[name] = info
            out_demos.append(info)
        if out_of_range:
            warnings.append(
                f"{out_of_range} demo(s) have actions outside [-1, 1] (robomimic expects normalised actions); "
                "imported as stored"
            )
        self.cameras = cameras
        dropped = ["states", "rewards", "dones", "next_obs (except goal frames)"]
        obs_keys = sorted(first["obs"].keys())
        kept = {f"{c}{IMAGE_SUFFIX}" for c in cameras} | {k for k, _ in PROPRIO_KEYS}
        dropped += [f"obs/{k}" for k in obs_keys if k not in kept]
        return {
            "file": os.path.abspath(path),
            "env_name": env_args.get("env_name"),
            "env_type": env_type,
            "env_version": env_args.get("env_version"),
            "control_freq": float(env_kwargs.get("control_freq", DEFAULT_CONTROL_FREQ)),
            "controller": _controller(env_kwargs),
            "reward_shaping": reward_shaping,
            "cameras": [{"name": c, "height": shapes[c][0], "width": shapes[c][1]} for c in cameras if c in shapes],
            "available_cameras": available,
            "demos": out_demos,
            "total_demos": len(all_demos),
            "filter_keys": {k: len(v) for k, v in masks.items()},
            "obs_keys": obs_keys,
            "dropped": dropped,
            "warnings": warnings,
            "versions": {"h5py": h5py.__version__, "hdf5": h5py.version.hdf5_version, "numpy": np.__version__},
        }

    def _check_demo(self, data, name, cameras, shapes, reward_shaping, reward_scale, warnings):
        """Shapes, dtypes and finiteness of one demo (metadata and the small arrays only)."""
        h5py = _h5py()
        g = data[name]
        where = f"/data/{name}"
        if not isinstance(g, h5py.Group):
            raise self._err("bad_layout", where, "is not a group")
        if "actions" not in g:
            raise self._err("bad_field", where, "has no actions dataset")
        if "obs" not in g:
            raise self._err("no_obs", where, f"has no obs/ group; regenerate observations with `{STATES_TO_OBS.format(file=self.path)}`")
        act = g["actions"]
        if act.ndim != 2:
            raise self._err(
                "bad_field", f"{where}/actions", f"has shape {tuple(act.shape)} (rank {act.ndim}); robomimic stores actions as (N, A)"
            )
        n = int(act.shape[0])
        if act.shape[1] != ACTION_DIM:
            raise self._err(
                "bad_field",
                f"{where}/actions",
                f"has {act.shape[1]} dimensions per step; only single-arm 7-d actions (OSC_POSE dx dy dz dax day daz "
                "gripper) map onto the robosuite suite",
            )
        if act.dtype.kind != "f":
            raise self._err("bad_field", f"{where}/actions", f"has dtype {act.dtype}, expected float")
        if n == 0:
            warnings.append(f"{where} has no steps; skipped")
            return None
        ns = g.attrs.get("num_samples")
        if ns is not None and int(ns) != n:
            warnings.append(f"{where}: attribute num_samples = {int(ns)} but actions has {n} rows; using {n}")
        a = act[()]
        bad = np.argwhere(~np.isfinite(a))
        if len(bad):
            t, j = (int(x) for x in bad[0])
            raise self._err(
                "bad_field",
                f"{where}/actions",
                f"has {len(bad)} non-finite value(s), the first at step {t} dimension {j} ({a[t, j]}); fix or "
                "drop this demo (e.g. a filter key without it: --filter-key)",
            )
        obs = g["obs"]
        for c in cameras:
            key = f"obs/{c}{IMAGE_SUFFIX}"
            if key not in g:
                raise self._err("bad_field", where, f"has no {key} (the first demo has it); every demo needs the chosen cameras")
            d = g[key]
            if d.dtype != np.uint8 or d.ndim != 4 or d.shape[3] != 3:
                raise self._err(
                    "bad_field",
                    f"{where}/{key}",
                    f"is {d.dtype} with shape {tuple(d.shape)}; images must be uint8 (N, H, W, 3) RGB "
                    "as robomimic's dataset_states_to_obs.py writes them",
                )
            if d.shape[0] != n:
                raise self._err("bad_field", f"{where}/{key}", f"has {d.shape[0]} frames for {n} actions")
            hw = (int(d.shape[1]), int(d.shape[2]))
            if shapes.setdefault(c, hw) != hw:
                raise self._err(
                    "bad_field", f"{where}/{key}", f"is {hw[0]}x{hw[1]}, but earlier demos are {shapes[c][0]}x{shapes[c][1]}"
                )
        missing = [k for k, _ in PROPRIO_KEYS if k not in obs]
        for k, dim in PROPRIO_KEYS:
            if k not in obs:
                continue
            d = obs[k]
            if d.shape != (n, dim) or d.dtype.kind != "f":
                raise self._err("bad_field", f"{where}/obs/{k}", f"is {d.dtype} {tuple(d.shape)}, expected float ({n}, {dim})")
            v = d[()]
            if not np.all(np.isfinite(v)):
                t = int(np.argwhere(~np.isfinite(v))[0][0])
                raise self._err("bad_field", f"{where}/obs/{k}", f"has a non-finite value at step {t}")
        success, first = self._success(g, where, n, reward_shaping, reward_scale, warnings)
        goal = None
        if first is not None and cameras and all(f"next_obs/{c}{IMAGE_SUFFIX}" in g for c in cameras):
            ok = all(g[f"next_obs/{c}{IMAGE_SUFFIX}"].shape == g[f"obs/{c}{IMAGE_SUFFIX}"].shape for c in cameras)
            goal = first if ok else None
        return {
            "name": name,
            "steps": n,
            "proprio": not missing,
            "proprio_missing": missing,
            "success": success,
            "first_success": first,
            "goal": goal,
            "out_of_range": bool(np.any(np.abs(a) > 1.0 + 1e-6)),
        }

    def _success(self, g, where, n, reward_shaping, reward_scale, warnings):
        """(success, first success transition). robomimic's reward at t is r(s_{t+1}) (the reward
        after action t): sparse rewards are > 0 exactly at success states; shaped ones reach the
        reward scale only there."""
        if "rewards" not in g:
            warnings.append(f"{where} has no rewards; success recorded as false")
            return False, None
        r = np.asarray(g["rewards"][()], dtype=np.float64).reshape(-1)
        if r.shape[0] != n:
            raise self._err("bad_field", f"{where}/rewards", f"has {r.shape[0]} values for {n} actions")
        if not reward_shaping:
            hit = r > 0
        elif isinstance(reward_scale, (int, float)) and reward_scale > 0:
            hit = r >= reward_scale * (1 - 1e-6)
        else:
            warnings.append(f"{where}: shaped rewards without a reward_scale; success recorded as false")
            return False, None
        if not hit.any():
            return False, None
        return True, int(np.argmax(hit))

    def demo(self, name: str, start: int, stop: int, goal=None):
        if name not in self.demos:
            raise EnvError("bad_request", f"demo {name!r} was not selected by 'open'")
        info = self.demos[name]
        if not (0 <= start < stop <= info["steps"]):
            raise EnvError("bad_request", f"steps [{start}, {stop}) outside demo {name} ({info['steps']} steps)")
        g = self.f["data"][name]
        per_step = sum(int(np.prod(g[f"obs/{c}{IMAGE_SUFFIX}"].shape[1:])) for c in self.cameras) + 8 * 16
        if per_step * (stop - start) > MAX_REPLY_BYTES:
            raise EnvError("bad_request", f"steps [{start}, {stop}) of {name} exceed {MAX_REPLY_BYTES} bytes; ask for fewer")
        blobs = {}
        for c in self.cameras:
            blobs[f"image/{c}"] = g[f"obs/{c}{IMAGE_SUFFIX}"][start:stop]
        blobs["action"] = np.asarray(g["actions"][start:stop], dtype=np.float64)
        if info["proprio"]:
            obs = g["obs"]
            blobs["proprio"] = np.concatenate(
                [np.asarray(obs[k][start:stop], dtype=np.float64) for k, _ in PROPRIO_KEYS], axis=1
            )
        if goal is not None:
            if goal != info["goal"]:
                raise EnvError("bad_request", f"demo {name} has goal transition {info['goal']}, not {goal}")
            for c in self.cameras:
                blobs[f"goal/{c}"] = g[f"next_obs/{c}{IMAGE_SUFFIX}"][goal]
        return {"name": name, "start": start, "stop": stop}, blobs


def _controller(env_kwargs: dict):
    cfg = env_kwargs.get("controller_configs")
    if not isinstance(cfg, dict):
        return None
    # robosuite < 1.5: {"type": "OSC_POSE", ...}; 1.5: composite {"type": "BASIC", "body_parts": {...}}
    arm = (cfg.get("body_parts") or {}).get("right") if isinstance(cfg.get("body_parts"), dict) else None
    if isinstance(arm, dict) and arm.get("type"):
        return f"{cfg.get('type')}/{arm['type']}"
    return cfg.get("type")


def main(argv=None) -> int:
    from .server import _claim_stdout, serve

    out = _claim_stdout()
    inp = os.fdopen(sys.stdin.fileno(), "rb", buffering=0, closefd=False)
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1:
        print("usage: python -m heetr_env.robomimic FILE.hdf5 (then framed requests on stdin)", file=sys.stderr)
        return 2
    reader = Reader(args[0])

    from . import PROTOCOL_VERSION, __version__

    def handle(header: dict, _blobs: dict):
        op = header.get("op")
        if op == "hello":
            h5py = _h5py()
            return {
                "protocol": PROTOCOL_VERSION,
                "server": __version__,
                "python": sys.version.split()[0],
                "versions": {"h5py": h5py.__version__, "numpy": np.__version__, "heetr_env": __version__},
            }, {}
        if op == "open":
            cameras = header.get("cameras")
            if cameras is not None and (not isinstance(cameras, list) or not all(isinstance(c, str) for c in cameras)):
                raise EnvError("bad_request", "'cameras' must be null or a list of camera names")
            max_demos = header.get("max_demos")
            if max_demos is not None and (isinstance(max_demos, bool) or not isinstance(max_demos, int) or max_demos < 0):
                raise EnvError("bad_request", "'max_demos' must be null or a non-negative integer")
            return reader.open(cameras, header.get("filter_key"), max_demos), {}
        if op == "demo":
            try:
                name, start, stop = str(header["name"]), int(header["start"]), int(header["stop"])
            except (KeyError, TypeError, ValueError) as exc:
                raise EnvError("bad_request", f"'demo' needs name, start, stop: {exc}") from exc
            return reader.demo(name, start, stop, header.get("goal"))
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
