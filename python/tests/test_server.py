"""The env server: framing, determinism of set_task variations, image orientation, the experts,
and error replies. Run: .venv/bin/python -m pytest python/tests"""

import io
import pickle
import struct
import subprocess
import sys

import numpy as np
import pytest

from heetr_env.client import Client, ServerError
from heetr_env.protocol import ProtocolError, encode_message, read_message


def test_protocol_round_trip():
    img = np.arange(2 * 3 * 3, dtype=np.uint8).reshape(2, 3, 3)
    vec = np.array([0.1, -1.0, 5e-324, 1e300])
    raw = encode_message({"op": "x", "n": 3}, {"image/a": img, "v": vec})
    header, blobs = read_message(io.BytesIO(raw))
    assert header == {"op": "x", "n": 3}
    assert blobs["image/a"].tobytes() == img.tobytes() and blobs["image/a"].shape == (2, 3, 3)
    assert blobs["v"].tobytes() == vec.tobytes()  # bit for bit
    assert read_message(io.BytesIO(b"")) is None
    with pytest.raises(ProtocolError):
        read_message(io.BytesIO(raw[:-1]))
    with pytest.raises(ProtocolError):
        read_message(io.BytesIO(struct.pack("<II", 6, 2) + b"[]"))


@pytest.fixture(scope="module")
def server():
    c = Client()
    yield c
    c.close()


def make(c, task="door-lock", cameras=("corner",), size=48, max_steps=500):
    return c.call({"op": "make", "suite": "metaworld", "task": task, "cameras": list(cameras),
                   "height": size, "width": size, "max_steps": max_steps})[0]["env"]


def test_error_replies_keep_the_server_alive(server):
    for req, kind in [
        ({"op": "make", "suite": "metaworld", "task": "no-such-task"}, "unknown_task"),
        ({"op": "make", "suite": "no-such-suite", "task": "Lift"}, "unknown_suite"),
        ({"op": "make", "suite": "metaworld", "task": "reach", "cameras": ["nope"]}, "unknown_camera"),
        ({"op": "make", "suite": "metaworld", "task": "reach", "max_steps": 501}, "bad_request"),
        ({"op": "frobnicate"}, "bad_request"),
        ({"op": "make", "suite": "metaworld", "task": 3}, "bad_request"),
    ]:
        with pytest.raises(ServerError) as e:
            server.call(req)
        assert e.value.kind == kind, (req, e.value)
    assert server.call({"op": "hello"})[0]["protocol"] == 1


def test_malformed_frame_ends_the_server_with_a_reply():
    c = Client()
    c.proc.stdin.write(struct.pack("<II", 8, 100) + b"xxxx")
    c.proc.stdin.flush()
    header, _ = read_message(c.proc.stdout)
    assert header["ok"] is False and header["error"]["kind"] == "protocol"
    assert c.proc.wait(timeout=30) == 3


def test_variations_match_ml1_and_are_deterministic(server):
    import metaworld
    from heetr_env.suites.metaworld import variation_tasks

    ml1 = metaworld.ML1("door-lock-v3", seed=0)
    ours_train = variation_tasks("door-lock-v3", "train", 60)
    ours_test = variation_tasks("door-lock-v3", "test", 50)
    assert len(ours_train) == 100
    for i in (0, 7, 49):
        assert np.array_equal(pickle.loads(ours_train[i].data)["rand_vec"], pickle.loads(ml1.train_tasks[i].data)["rand_vec"])
        assert np.array_equal(pickle.loads(ours_test[i].data)["rand_vec"], pickle.loads(ml1.test_tasks[i].data)["rand_vec"])
    train = {tuple(pickle.loads(t.data)["rand_vec"]) for t in ours_train}
    test = {tuple(pickle.loads(t.data)["rand_vec"]) for t in variation_tasks("door-lock-v3", "test", 100)}
    assert len(train) == 100 and not (train & test), "train and test variations are disjoint"

    # bit-identical initial state: same server after other resets, and a fresh server process
    make(server)
    h1, b1 = server.call({"op": "reset", "split": "train", "variation": 5})
    server.step([0.3, -0.2, 0.1, 1.0])
    server.call({"op": "reset", "split": "train", "variation": 6})
    h2, b2 = server.call({"op": "reset", "split": "train", "variation": 5})
    assert b1["image/corner"].tobytes() == b2["image/corner"].tobytes()
    assert b1["proprio"].tobytes() == b2["proprio"].tobytes()
    assert h1["variation_info"] == h2["variation_info"]
    other = Client()
    try:
        make(other)
        _, b3 = other.call({"op": "reset", "split": "train", "variation": 5})
    finally:
        other.close()
    assert b3["image/corner"].tobytes() == b1["image/corner"].tobytes()
    assert b3["proprio"].tobytes() == b1["proprio"].tobytes()


def test_corner_images_are_upright():
    """Our frame equals a render from the corner camera rotated 180 degrees about its view axis
    (the model-side fix from sim-facts), and differs from the raw render."""
    import mujoco
    from heetr_env.suites.metaworld import MetaWorldEnv

    env = MetaWorldEnv("pick-place", ["corner"], 64, 64, 500, {})
    try:
        assert env.rotate == {"corner": True}
        _, blobs = env.reset("train", 0, False)
        ours = blobs["image/corner"].astype(int)
        m, d = env.env.model, env.env.data
        r = mujoco.Renderer(m, 64, 64)
        r.update_scene(d, camera="corner")
        raw = r.render().astype(int)
        cid = m.camera("corner").id
        q = np.zeros(4)
        mujoco.mju_mulQuat(q, m.cam_quat[cid].copy(), np.array([0.0, 0.0, 0.0, 1.0]))
        m.cam_quat[cid] = q
        mujoco.mj_forward(m, d)
        r.update_scene(d, camera="corner")
        upright = r.render().astype(int)
        r.close()
        assert np.abs(ours - upright).mean() < 1.0, np.abs(ours - upright).mean()
        assert np.abs(ours - raw).mean() > 10.0
    finally:
        env.close()


def test_expert_solves_an_easy_task(server):
    """door-unlock: the expert (goal injected) succeeds within 200 steps on variations 0-2."""
    make(server, task="door-unlock", cameras=(), max_steps=200)
    for v in range(3):
        h, b = server.call({"op": "reset", "split": "train", "variation": v, "expert": True})
        assert "image/corner" not in b and b["proprio"].shape == (8,)
        for _ in range(200):
            h, b = server.step(b["expert_action"], expert=True)
            if h["success"] or h["truncated"]:
                break
        assert h["success"], f"variation {v}: no success after {h['t']} steps"


def test_goal_injection_matters(server):
    """reach-v3 reads the goal from obs[-3:]; with the goal injected the expert reaches it."""
    make(server, task="reach", cameras=(), max_steps=150)
    h, b = server.call({"op": "reset", "split": "train", "variation": 0, "expert": True})
    for _ in range(150):
        h, b = server.step(b["expert_action"], expert=True)
        if h["success"]:
            break
    assert h["success"]


def test_stray_prints_do_not_corrupt_the_protocol():
    """Python prints and C-level writes to fd 1 after startup land on stderr, not in the stream."""
    import os

    code = (
        "import os, sys, heetr_env.server as s\n"
        "orig = s._claim_stdout\n"
        "def claim():\n"
        "    f = orig(); print('py noise'); os.write(1, b'c noise\\n'); return f\n"
        "s._claim_stdout = claim\n"
        "sys.exit(s.main())\n"
    )
    pkg = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env = dict(os.environ, PYTHONPATH=pkg, MUJOCO_GL="egl")
    p = subprocess.run([sys.executable, "-c", code], input=encode_message({"op": "hello"}), capture_output=True, env=env, timeout=60)
    header, _ = read_message(io.BytesIO(p.stdout))
    assert header["ok"] and header["protocol"] == 1
    assert b"py noise" in p.stderr and b"c noise" in p.stderr
