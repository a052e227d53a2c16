"""Simulation suites behind the env server. Each suite module is imported lazily, on the first
`make` that names it, so a broken install of one suite is an error reply, not a dead server."""

from __future__ import annotations

import importlib

import numpy as np

SUITES = {"metaworld": "heetr_env.suites.metaworld", "robosuite": "heetr_env.suites.robosuite"}


class EnvError(Exception):
    """An error the server reports to the client as {"ok": false, "error": {kind, message}}.

    kind is one of: bad_request, unknown_suite, unknown_task, unknown_camera, import_error,
    gl_error, state_error, env_error.
    """

    def __init__(self, kind: str, message: str):
        super().__init__(message)
        self.kind = kind
        self.message = message


def check_step(obs, t: int, max_steps: int, action, dim: int, what: str) -> None:
    """The checks every suite's `step` makes before touching its env: reset first, a finite
    `dim`-d action, the episode not over. `what` names the action space in the message."""
    if obs is None:
        raise EnvError("state_error", "step before reset")
    if action.shape != (dim,):
        raise EnvError("bad_request", f"{what} actions are {dim}-d, got shape {list(action.shape)}")
    if not np.all(np.isfinite(action)):
        raise EnvError("bad_request", f"action has a non-finite value: {action.tolist()}")
    if t >= max_steps:
        raise EnvError("state_error", f"episode is over (max_steps {max_steps} reached); reset first")


def load_suite(name: str):
    if name not in SUITES:
        raise EnvError("unknown_suite", f"unknown suite {name!r}; known suites: {', '.join(sorted(SUITES))}")
    try:
        return importlib.import_module(SUITES[name])
    except ImportError as exc:
        raise EnvError(
            "import_error",
            f"cannot import suite {name!r}: {exc}. Is the Python env set up? Run scripts/setup_python.sh",
        ) from exc
