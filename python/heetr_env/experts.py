"""Scripted experts. They act on the *privileged* state (the full simulator observation, goal
included); the learner never sees that state, only images and the proprio vector."""

from __future__ import annotations

import numpy as np


class MetaWorldExpert:
    """Meta-World's own scripted policy for a v3 task, with the goal injected.

    In the ML benchmarks the goal slot obs[36:39] is zeroed (partially observable), and 24 of
    the 50 policies read their target from it, so they fail without it (sim-facts section 3).
    We give the expert `env._target_pos` there; the observation the learner gets is untouched.
    """

    def __init__(self, task: str):
        from metaworld.policies import ENV_POLICY_MAP

        self.policy = ENV_POLICY_MAP[task]()

    def act(self, env, obs: np.ndarray) -> np.ndarray:
        o = np.array(obs, dtype=np.float64, copy=True)
        o[36:39] = env._target_pos
        a = np.asarray(self.policy.get_action(o), dtype=np.float64)
        return np.clip(a, -1.0, 1.0)
