"""`python -m heetr_env.server`: one simulated env, driven over stdin/stdout.

Requests and replies are framed messages (heetr_env.protocol). The server answers every request
with exactly one reply, in order. Errors are replies too ({"ok": false, "error": {...}}); only a
framing error or EOF on stdin ends the process. Anything a library prints goes to stderr: the
protocol owns the real stdout file descriptor, and fd 1 is pointed at stderr before any
simulator is imported.

Requests (header "op"; see docs/ENV_PROTOCOL.md):
  hello   {gl?: bool}                               -> {protocol, server, versions, suites, gl_backend}
  tasks   {suite}                                   -> {benchmarks: {name: [task, ...]}}
  make    {suite, task, cameras, height, width, max_steps, options}  -> {env: {...}}
  reset   {split, variation, expert?: bool}         -> observation + {variation_info}
  step    {expert?: bool} + blob "action" (f64)     -> observation
  expert  {}                                        -> blob "action" (f64)
  close   {}                                        -> {} and the server exits
An observation reply: {t, reward, success, truncated} + blobs "image/<camera>" (u8 HxWx3,
upright), "proprio" (f64), and "expert_action" (f64) when asked for.
"""

from __future__ import annotations

import os
import sys
import time
import traceback


def _claim_stdout():
    """Keep the real stdout for the protocol; send fd 1 (prints, C libraries) to stderr."""
    proto_fd = os.dup(1)
    os.dup2(2, 1)
    sys.stdout = os.fdopen(1, "w", buffering=1, closefd=False)
    return os.fdopen(proto_fd, "wb", buffering=0)


def main() -> int:
    os.environ.setdefault("MUJOCO_GL", "egl")
    out = _claim_stdout()
    inp = os.fdopen(sys.stdin.fileno(), "rb", buffering=0, closefd=False)
    import warnings

    # Meta-World's policies warn "Constant(s) may be too high" on every construction.
    warnings.filterwarnings("ignore", category=UserWarning)

    from . import PROTOCOL_VERSION, __version__
    from .suites import EnvError, SUITES, load_suite

    state = {"env": None}

    def handle(header: dict, blobs: dict):
        op = header.get("op")
        env = state["env"]
        if op == "hello":
            import numpy

            reply = {
                "protocol": PROTOCOL_VERSION,
                "server": __version__,
                "python": sys.version.split()[0],
                "versions": {"numpy": numpy.__version__, "heetr_env": __version__},
                "suites": sorted(SUITES),
                "gl_backend": os.environ.get("MUJOCO_GL", ""),
            }
            if header.get("gl"):
                try:
                    import mujoco

                    ctx = mujoco.GLContext(8, 8)
                    ctx.make_current()
                    ctx.free()
                except Exception as exc:  # noqa: BLE001
                    raise EnvError(
                        "gl_error",
                        f"cannot create an offscreen GL context with MUJOCO_GL={reply['gl_backend']}: {exc}",
                    ) from exc
            return reply, {}
        if op == "tasks":
            suite = load_suite(_str(header, "suite"))
            return {"benchmarks": suite.benchmarks(), "versions": suite.versions()}, {}
        if op == "make":
            suite_name = _str(header, "suite")
            suite = load_suite(suite_name)
            cameras = header.get("cameras", [])
            if not isinstance(cameras, list) or not all(isinstance(c, str) for c in cameras):
                raise EnvError("bad_request", "'cameras' must be a list of camera names")
            new = suite.make(
                _str(header, "task"),
                cameras,
                _int(header, "height", 84),
                _int(header, "width", 84),
                _int(header, "max_steps", 500),
                header.get("options") or {},
            )
            if env is not None:  # replaced only once the new env is built
                env.close()
            state["env"] = new
            desc = new.describe()
            desc["versions"] = suite.versions()
            return {"env": desc}, {}
        if op == "close":
            if env is not None:
                env.close()
                state["env"] = None
            return {}, {}
        if op not in ("reset", "step", "expert"):
            raise EnvError("bad_request", f"unknown op {op!r}")
        if env is None:
            raise EnvError("state_error", f"{op!r} before 'make'")
        if op == "reset":
            return env.reset(_str(header, "split", "train"), _int(header, "variation"), bool(header.get("expert")))
        if op == "step":
            if "action" not in blobs:
                raise EnvError("bad_request", "'step' needs a blob named 'action'")
            return env.step(blobs["action"].astype("f8").reshape(-1), bool(header.get("expert")))
        return {}, {"action": env.expert_action()}

    def _str(h, key, default=None):
        v = h.get(key, default)
        if not isinstance(v, str):
            raise EnvError("bad_request", f"field {key!r} must be a string, got {v!r}")
        return v

    def _int(h, key, default=None):
        v = h.get(key, default)
        if isinstance(v, bool) or not isinstance(v, int):
            raise EnvError("bad_request", f"field {key!r} must be an integer, got {v!r}")
        return v

    rc = serve(inp, out, handle)
    if rc == 0 and state["env"] is not None:
        state["env"].close()
    return rc


def serve(inp, out, handle) -> int:
    """Answer framed requests with `handle(header, blobs) -> (reply, blobs)` until EOF on `inp`
    (0), a successful `close` (0) or a malformed frame (3, after one `protocol` error reply).

    `EnvError`s become error replies of their kind; any other exception is an `env_error` reply
    whose traceback also goes to stderr, and the loop keeps serving. Shared by the env server and
    the robomimic reader (heetr_env.robomimic), so both speak the protocol the same way.
    """
    from .protocol import ProtocolError, read_message, write_message
    from .suites import EnvError

    while True:
        try:
            msg = read_message(inp)
        except ProtocolError as exc:
            write_message(out, {"ok": False, "error": {"kind": "protocol", "message": str(exc)}})
            return 3
        if msg is None:  # the client went away
            return 0
        header, blobs = msg
        t0 = time.perf_counter()
        try:
            reply, rblobs = handle(header, blobs)
            reply = {"ok": True, **reply}
        except EnvError as exc:
            reply, rblobs = {"ok": False, "error": {"kind": exc.kind, "message": exc.message}}, {}
        except Exception as exc:  # noqa: BLE001 - a bug or a simulator failure: report, keep serving
            tb = traceback.format_exc()
            print(tb, file=sys.stderr, flush=True)
            reply = {
                "ok": False,
                "error": {"kind": "env_error", "message": f"{type(exc).__name__}: {exc}", "traceback": tb},
            }
            rblobs = {}
        reply["ms"] = round((time.perf_counter() - t0) * 1000.0, 3)
        write_message(out, reply, rblobs)
        if header.get("op") == "close" and reply["ok"]:
            return 0


if __name__ == "__main__":
    sys.exit(main())
