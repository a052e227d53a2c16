"""Simplified meshes for the renderer (option `mesh_detail`): fewer faces, the same physics,
nearly the same frames, and bad values refused."""

import numpy as np
import pytest

from heetr_env.suites import EnvError
from heetr_env.suites.metaworld import MetaWorldEnv


def rollout(env, steps):
    """The expert from train variation 3: proprio, rewards and frames of every step."""
    h, b = env.reset("train", 3, True)
    out = [(b["proprio"].copy(), h["reward"], b["image/corner"].copy())]
    for _ in range(steps):
        h, b = env.step(b["expert_action"], True)
        out.append((b["proprio"].copy(), h["reward"], b["image/corner"].copy()))
    return out


@pytest.mark.parametrize("task", ["door-lock", "box-close"])
def test_simplified_meshes_keep_the_physics_and_the_picture(task):
    full = MetaWorldEnv(task, ["corner"], 84, 84, 500, {})
    low = MetaWorldEnv(task, ["corner"], 84, 84, 500, {"mesh_detail": 0.1})
    try:
        before, after = low.mesh_faces
        assert full.mesh_faces == (before, before)
        assert after < 0.25 * before, (before, after)
        assert low.describe()["mesh_detail"] == 0.1 and low.describe()["mesh_faces"] == [before, after]
        a, b = rollout(full, 60), rollout(low, 60)
        for t, ((pa, ra, ia), (pb, rb, ib)) in enumerate(zip(a, b)):
            # the physics never reads the face lists: bit for bit the same states and rewards
            assert pa.tobytes() == pb.tobytes() and ra == rb, f"step {t}"
            diff = np.abs(ia.astype(int) - ib)
            assert diff.mean() < 3.0, f"step {t}: mean abs difference {diff.mean():.2f} grey levels"
        assert any(not np.array_equal(ia, ib) for (_, _, ia), (_, _, ib) in zip(a, b)), "nothing was simplified"
    finally:
        full.close()
        low.close()


@pytest.mark.parametrize("bad", [0, -0.5, 1.5, "0.1", True])
def test_bad_mesh_detail_is_refused(bad):
    with pytest.raises(EnvError, match="mesh_detail must be a number in"):
        MetaWorldEnv("door-lock", ["corner"], 84, 84, 500, {"mesh_detail": bad})
