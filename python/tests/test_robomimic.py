"""The robomimic reader (heetr_env.robomimic): demo order, filter keys, proprio, success, the
errors for files it cannot import, and one round trip over the protocol.
Run: .venv/bin/python -m pytest python/tests/test_robomimic.py"""

import os
import sys

import numpy as np
import pytest

pytest.importorskip("h5py")

from heetr_env.client import Client, ServerError  # noqa: E402
from heetr_env.robomimic import Reader, demo_order  # noqa: E402
from heetr_env.suites import EnvError  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import make_robomimic  # noqa: E402


def made(tmp_path, variant="good", **kw):
    path = str(tmp_path / f"{variant}.hdf5")
    make_robomimic.write(path, variant, **kw)
    return path


def test_demo_order_is_integer_sorted():
    names = ["demo_10", "demo_2", "demo_0", "demo_1", "mask", "demo_x"]
    assert demo_order(names) == (["demo_0", "demo_1", "demo_2", "demo_10"], ["mask", "demo_x"])
    assert sorted(["demo_10", "demo_2"]) == ["demo_10", "demo_2"]  # what lexicographic order would do


def test_open_orders_decodes_filter_keys_and_maps_proprio(tmp_path):
    r = Reader(made(tmp_path))
    o = r.open()
    assert [d["name"] for d in o["demos"]] == ["demo_0", "demo_2", "demo_10"]
    assert [d["steps"] for d in o["demos"]] == [5, 7, 8]
    assert o["env_name"] == "Lift" and o["control_freq"] == 20.0 and o["controller"] == "OSC_POSE"
    assert [c["name"] for c in o["cameras"]] == ["agentview", "robot0_eye_in_hand"]
    assert o["filter_keys"] == {"train": 2, "valid": 1}
    assert [d["filter_keys"] for d in o["demos"]] == [["train"], ["valid"], ["train"]]
    # sparse rewards: r[t] > 0 means the state after action t is a success
    assert [(d["success"], d["first_success"]) for d in o["demos"]] == [(True, 4), (True, 4), (False, None)]
    assert "obs/object" in o["dropped"] and "states" in o["dropped"]
    # the mask lists demo_10 before demo_0 (bytes); the reader decodes and integer-sorts it
    o = r.open(filter_key="train")
    assert [d["name"] for d in o["demos"]] == ["demo_0", "demo_10"]
    assert [d["name"] for d in r.open(max_demos=2)["demos"]] == ["demo_0", "demo_2"]
    h, b = r.demo("demo_2", 1, 3, goal=4)
    assert b["proprio"].shape == (2, 9) and b["proprio"][0, 0] == 1000 + 200 + 1
    assert b["proprio"][0, 8] == 1201 + 1.0  # gripper_qpos[1] = j 8
    assert b["action"].shape == (2, 7) and b["action"][1, 6] == (2 * 8 + 2 * 2 + 6) / 256 - 0.5
    img = b["image/agentview"]
    assert img.dtype == np.uint8 and img.shape == (2, 8, 8, 3)
    assert img[0, 0, 1, 2] == (0 + 2 * 7 + 1 * 3 + 0 * 5 + 1 * 11 + 2 * 17) % 256  # row 0 = top, as stored
    assert np.array_equal(b["goal/robot0_eye_in_hand"], make_robomimic.pixels(1, 2, 8, 8, 8)[5])
    r.close()


def test_missing_proprio_key_is_absence_not_an_error(tmp_path):
    o = Reader(made(tmp_path, "no_gripper")).open(cameras=["agentview_image"])
    assert [c["name"] for c in o["cameras"]] == ["agentview"]
    assert all(not d["proprio"] and d["proprio_missing"] == ["robot0_gripper_qpos"] for d in o["demos"])


@pytest.mark.parametrize(
    "variant, kind, needle",
    [
        ("no_obs", "no_obs", "dataset_states_to_obs.py"),
        ("no_data", "bad_layout", "not robomimic's layout"),
        ("no_demos", "bad_layout", "no demo_<i> groups"),
        ("image_dtype", "bad_field", "obs/agentview_image is float32"),
        ("image_shape", "bad_field", "images must be uint8 (N, H, W, 3)"),
        ("actions_rank", "bad_field", "/data/demo_0/actions has shape (5,) (rank 1)"),
        ("nan_actions", "bad_field", "/data/demo_2/actions has 1 non-finite value(s), the first at step 3 dimension 4 (nan)"),
    ],
)
def test_bad_files_are_named_errors(tmp_path, variant, kind, needle):
    path = made(tmp_path, variant)
    with pytest.raises(EnvError) as e:
        Reader(path).open()
    assert e.value.kind == kind and needle in e.value.message and path in e.value.message, e.value.message


def test_no_obs_says_how_to_regenerate(tmp_path):
    with pytest.raises(EnvError) as e:
        Reader(made(tmp_path, "no_obs")).open()
    m = e.value.message
    assert "states and actions only" in m and "convert_robosuite.py" in m and "--camera_names agentview" in m


def test_unknown_camera_and_filter_key_list_the_choices(tmp_path):
    r = Reader(made(tmp_path))
    with pytest.raises(EnvError) as e:
        r.open(cameras=["frontview"])
    assert e.value.kind == "unknown_camera" and "agentview, robot0_eye_in_hand" in e.value.message
    with pytest.raises(EnvError) as e:
        r.open(filter_key="20_percent")
    assert e.value.kind == "unknown_filter_key" and "train, valid" in e.value.message


def test_not_hdf5_and_missing_file(tmp_path):
    p = tmp_path / "x.hdf5"
    p.write_bytes(b"not an hdf5 file at all")
    with pytest.raises(EnvError) as e:
        Reader(str(p)).open()
    assert e.value.kind == "not_hdf5"
    with pytest.raises(EnvError) as e:
        Reader(str(tmp_path / "nope.hdf5")).open()
    assert e.value.kind == "not_found"


def test_protocol_round_trip(tmp_path):
    c = Client(module="heetr_env.robomimic", args=[made(tmp_path)])
    try:
        assert c.call({"op": "hello"})[0]["versions"]["h5py"]
        o = c.call({"op": "open", "cameras": None})[0]
        assert [d["name"] for d in o["demos"]] == ["demo_0", "demo_2", "demo_10"]
        h, b = c.call({"op": "demo", "name": "demo_10", "start": 0, "stop": 8})
        assert np.array_equal(b["image/agentview"], make_robomimic.pixels(0, 10, 8, 8, 8))
        assert b["action"].tobytes() == make_robomimic.actions(10, 8).tobytes()
        with pytest.raises(ServerError) as e:
            c.call({"op": "demo", "name": "demo_10", "start": 0, "stop": 9})
        assert e.value.kind == "bad_request"
    finally:
        c.close()
