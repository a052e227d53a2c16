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


CAMS = ["agentview", "robot0_eye_in_hand"]


def _lift(c, size=32):
    c.call({"op": "make", "suite": "robosuite", "task": "Lift", "cameras": CAMS, "height": size, "width": size,
            "max_steps": 700})


def _episode(c, variation, steps):
    """Images, proprio and expert actions of `steps` expert steps from variation `variation`."""
    _, b = c.call({"op": "reset", "split": "train", "variation": variation, "expert": True})
    out = [b]
    for _ in range(steps):
        _, b = c.step(b["expert_action"], expert=True)
        out.append(b)
    return out


def _first_difference(a, b):
    for t, (x, y) in enumerate(zip(a, b)):
        for k in x:
            if x[k].tobytes() != y[k].tobytes():
                return t, k
    return None


def test_an_episode_depends_only_on_its_variation():
    """The same variation gives the same bytes (images, proprio, expert actions) after another
    variation in between, after a second `make` replaced the server's env (as `heetr collect` and
    `heetr eval` do: a probe make, then the worker's), and in a fresh server. Before the fix the
    replaced env's render context freed the new one's GL objects: every image was uninitialised
    memory, different in every run."""
    a = Client()
    try:
        a.call({"op": "hello", "gl": True})
        _lift(a)
        _lift(a)  # replaces the first env
        first = _episode(a, 0, 6)
        _episode(a, 1, 3)
        again = _episode(a, 0, 6)
    finally:
        a.close()
    b = Client()
    try:
        _lift(b)
        fresh = _episode(b, 0, 6)
    finally:
        b.close()
    assert _first_difference(first, again) is None
    assert _first_difference(first, fresh) is None
    # and the image is a real render: the table top fills most of agentview
    assert first[0]["image/agentview"].mean() > 100 and first[0]["image/agentview"].std() > 10


def test_garbage_collection_does_not_break_rendering():
    """The render context that robosuite's hard reset drops (in a reference cycle) is freed by the
    suite in its own GL context: a later garbage collection leaves the live renders alone."""
    import gc

    from heetr_env.suites import robosuite as rs

    env = rs.make_raw("Lift", ["agentview"], 32, 32)
    try:
        before = rs.seeded_reset(env, "train", 0)["agentview_image"].copy()
        gc.collect()
        after = rs.seeded_reset(env, "train", 0)["agentview_image"].copy()
    finally:
        rs.close_raw(env)
    assert np.array_equal(before, after)
