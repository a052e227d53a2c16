"""The robosuite suite: a reset/step round trip through the server, seeded variations, upright
images, error replies, and the Lift expert. Skipped when robosuite is not installed (run
scripts/setup_python.sh). Run: .venv/bin/python -m pytest python/tests/test_robosuite.py"""

import numpy as np
import pytest

pytest.importorskip("robosuite")

from heetr_env.client import Client, ServerError  # noqa: E402


@pytest.fixture(scope="module")
def server():
    c = Client()
    yield c
    c.close()


def test_round_trip_shapes_and_seeded_variations(server):
    env = server.call({"op": "make", "suite": "robosuite", "task": "lift", "cameras": ["agentview", "robot0_eye_in_hand"],
                       "height": 84, "width": 84, "max_steps": 700})[0]["env"]
    assert env["task"] == "Lift" and env["action_dim"] == 7 and env["control_hz"] == 20.0
    assert len(env["proprio_names"]) == 9 and [c["rotated_180"] for c in env["cameras"]] == [False, False]
    h, b = server.call({"op": "reset", "split": "train", "variation": 0, "expert": True})
    assert h["t"] == 0 and h["variation_info"]["split"] == "train" and not h["success"]
    for cam in ("agentview", "robot0_eye_in_hand"):
        assert b[f"image/{cam}"].shape == (84, 84, 3) and b[f"image/{cam}"].dtype == np.uint8
    assert b["proprio"].shape == (9,) and b["expert_action"].shape == (7,)
    first = (b["proprio"].copy(), b["image/agentview"].copy())
    h2, b2 = server.step(b["expert_action"], expert=True)
    assert h2["t"] == 1 and b2["proprio"].shape == (9,)
    assert not np.array_equal(b2["proprio"][:3], first[0][:3])  # the arm moved
    # the same variation again: the same initial state; another split: another one
    _, b3 = server.call({"op": "reset", "split": "train", "variation": 0})
    assert np.array_equal(b3["proprio"], first[0]) and np.array_equal(b3["image/agentview"], first[1])
    _, b4 = server.call({"op": "reset", "split": "test", "variation": 0})
    assert not np.array_equal(b4["image/agentview"], first[1])
    with pytest.raises(ServerError) as e:
        server.step(np.zeros(4))
    assert e.value.kind == "bad_request"


def test_error_replies(server):
    for req, kind in [
        ({"op": "make", "suite": "robosuite", "task": "Lfit"}, "unknown_task"),
        ({"op": "make", "suite": "robosuite", "task": "Lift", "cameras": ["corner"]}, "unknown_camera"),
    ]:
        with pytest.raises(ServerError) as e:
            server.call(req)
        assert e.value.kind == kind, (req, e.value)
    tasks = server.call({"op": "tasks", "suite": "robosuite"})[0]["benchmarks"]
    assert len(tasks["paper"]) == 9 and "NutAssemblyRound" in tasks["paper"]


def test_images_are_upright():
    """The suite's image equals an independent mujoco.Renderer render of the same camera
    (mujoco's Renderer returns row 0 = top), not its vertical flip."""
    import mujoco

    from heetr_env.suites import robosuite as rs

    env = rs.make_raw("Lift", ["agentview"], 64, 64)
    obs = rs.seeded_reset(env, "train", 0)
    img = obs["agentview_image"].astype(np.float64)
    assert img.shape == (64, 64, 3)
    r = mujoco.Renderer(env.sim.model._model, 64, 64)
    r.update_scene(env.sim.data._data, camera="agentview")
    ref = r.render().astype(np.float64)
    r.close()
    env.close()
    same = np.abs(img - ref).mean()
    flipped = np.abs(img - ref[::-1]).mean()
    # (not bit-equal: robosuite renders through its own context; the flip is what matters)
    assert flipped > 4 * same, (same, flipped)


@pytest.mark.parametrize("variation", [0, 1])
def test_lift_expert_succeeds(variation):
    from heetr_env.robosuite_experts import make_expert
    from heetr_env.suites import robosuite as rs

    env = rs.make_raw("Lift", [])
    expert = make_expert("Lift", env)
    obs = rs.seeded_reset(env, "test", variation)
    expert.reset(obs)
    ok = False
    for _ in range(120):
        obs, _, _, _ = env.step(expert.act(obs))
        if env._check_success():
            ok = True
            break
    env.close()
    assert ok
