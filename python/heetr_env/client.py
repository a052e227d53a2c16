"""A minimal Python client for the env server (tests and benchmarks; the real client is Rust)."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np

from .protocol import encode_message, read_message


class ServerError(Exception):
    def __init__(self, kind: str, message: str):
        super().__init__(f"{kind}: {message}")
        self.kind = kind


class Client:
    def __init__(self, python: str = sys.executable, gl: str | None = None, module: str = "heetr_env.server", args=()):
        env = dict(os.environ)
        env.setdefault("MUJOCO_GL", gl or "egl")
        here = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
        env["PYTHONPATH"] = here + os.pathsep + env.get("PYTHONPATH", "")
        self.proc = subprocess.Popen(
            [python, "-m", module, *args], stdin=subprocess.PIPE, stdout=subprocess.PIPE, env=env
        )

    def call(self, header: dict, blobs: dict | None = None):
        self.proc.stdin.write(encode_message(header, blobs))
        self.proc.stdin.flush()
        msg = read_message(self.proc.stdout)
        if msg is None:
            raise ServerError("died", f"server exited with {self.proc.wait()}")
        reply, rblobs = msg
        if not reply.get("ok"):
            raise ServerError(reply["error"]["kind"], reply["error"]["message"])
        return reply, rblobs

    def step(self, action, expert=False):
        return self.call({"op": "step", "expert": expert}, {"action": np.asarray(action, dtype=np.float64)})

    def close(self):
        if self.proc.poll() is None:
            try:
                self.call({"op": "close"})
            except Exception:  # noqa: BLE001
                pass
            self.proc.stdin.close()
            self.proc.wait(timeout=30)
