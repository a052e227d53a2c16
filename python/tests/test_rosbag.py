"""The ROS 2 bag reader (heetr_env.rosbag) on bags written by the MCAP ROS 2 writer
(make_rosbag.py): the sync rule, leading frames, gap split, image encodings and resizing, field
mapping, the errors for bags it cannot import, and one round trip over the protocol.
Run: .venv/bin/python -m pytest python/tests/test_rosbag.py"""

import os
import sys

import numpy as np
import pytest

pytest.importorskip("mcap_ros2")

from heetr_env.client import Client, ServerError  # noqa: E402
from heetr_env.rosbag import Reader, bag_files, fit  # noqa: E402
from heetr_env.suites import EnvError  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import make_rosbag as mk  # noqa: E402

MS = 10**6


def bag(tmp_path, variant="good"):
    path = str(tmp_path / (f"{variant}" if variant == "dir" else f"{variant}.mcap"))
    mk.write(path, variant)
    return path


def mapping(**over):
    m = {
        "source": "map.toml",
        "cameras": [
            {"name": "front", "topic": "/cam/front/image_raw", "role": "primary"},
            {"name": "wrist", "topic": "/cam/wrist/image_raw/compressed", "role": "wrist"},
        ],
        "proprio": {"topic": "/joint_states", "fields": [], "joints": ["j0", "j1", "j2"]},
        "action": {"topic": "/cmd_vel", "fields": ["linear", "angular.z"], "joints": None},
    }
    m.update(over)
    return m


def expected_proprio(t_ns):
    m = (t_ns - mk.T0 - 150 * MS) // (20 * MS)  # the latest joint state at or before t
    return [10 * j + m / 64 for j in range(3)]


def expected_action(t_ns):
    m = (t_ns - mk.T0) // (50 * MS)  # equal log times count as "at or before"
    return [m / 8, -m / 8, 0.5, m / 16]


def read_all(r, index):
    r.start(index)
    parts = []
    while True:
        h, b = r.next(7)
        parts.append(b)
        if h["done"]:
            break
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def test_sync_takes_the_latest_message_at_or_before_each_primary_frame(tmp_path):
    r = Reader()
    o = r.open([bag(tmp_path)], mapping(), [8, 8])
    (ep,) = o["episodes"]
    # frame 0: no wrist frame and no joint state yet; frame 1 (100 ms): no joint state (150 ms)
    assert ep["dropped_leading"] == 2 and ep["steps"] == mk.FRAMES - 2
    assert ep["control_hz"] == 10.0 and ep["start_ns"] == mk.T0 + 200 * MS
    assert o["bags"][0]["names"] == {
        "proprio": ["j0", "j1", "j2"],
        "action": ["linear.x", "linear.y", "linear.z", "angular.z"],
    }
    assert "/chatter" in o["bags"][0]["topics"]
    b = read_all(r, 0)
    for s in range(ep["steps"]):
        k = s + 2
        t = mk.T0 + k * 100 * MS
        assert np.array_equal(b["image/front"][s], mk.pixels(0, k)), s
        assert np.array_equal(b["image/wrist"][s], mk.pixels(1, k - 1)), s  # 30 ms after the front frame
        assert b["proprio"][s].tolist() == expected_proprio(t), s
        assert b["action"][s].tolist() == expected_action(t), s


def test_joint_state_defaults_to_position_in_the_first_messages_order(tmp_path):
    r = Reader()
    m = mapping(proprio={"topic": "/joint_states", "fields": [], "joints": None})
    o = r.open([bag(tmp_path)], m, [8, 8])
    assert o["bags"][0]["names"]["proprio"] == ["j2", "j0", "j1"]
    m = mapping(proprio={"topic": "/joint_states", "fields": ["position", "velocity"], "joints": ["j1"]})
    o = r.open([bag(tmp_path)], m, [8, 8])
    assert o["bags"][0]["names"]["proprio"] == ["position.j1", "velocity.j1"]
    r.start(0)
    _, b = r.next(1)
    p = expected_proprio(mk.T0 + 200 * MS)[1]
    assert b["proprio"][0].tolist() == [p, -p]


def test_a_gap_splits_episodes_and_camera_only_is_video_only(tmp_path):
    r = Reader()
    path = bag(tmp_path, "gap")
    m = {"source": "map.toml", "cameras": [{"name": "front", "topic": "/cam/front/image_raw"}]}
    o = r.open([path], m, [8, 8])
    assert [e["steps"] for e in o["episodes"]] == [2 * mk.FRAMES]  # no split without split_gap
    o = r.open([path], m, [8, 8], split_gap=1.0)
    assert [(e["segment"], e["steps"], e["dropped_leading"]) for e in o["episodes"]] == [
        (0, mk.FRAMES, 0),
        (1, mk.FRAMES, 0),
    ]
    b = read_all(r, 1)
    assert set(b) == {"image/front"}
    assert np.array_equal(b["image/front"][0], mk.pixels(0, mk.FRAMES))


@pytest.mark.parametrize("variant", ["bgr", "mono", "jpeg"])
def test_encodings_decode_to_rgb(tmp_path, variant):
    r = Reader()
    r.open([bag(tmp_path, variant)], mapping(), [8, 8])
    b = read_all(r, 0)
    front, wrist = b["image/front"][0], b["image/wrist"][0]
    if variant == "bgr":
        assert np.array_equal(front, mk.pixels(0, 2))
    if variant == "mono":
        want = mk.pixels(0, 2)[:, :, :1]
        assert np.array_equal(front, np.repeat(want, 3, axis=2))
    if variant == "jpeg":
        diff = np.abs(wrist.astype(int) - mk.pixels(1, 1).astype(int))
        assert diff.mean() < 12, diff.mean()  # lossy, but the same picture


def test_frames_are_centre_cropped_then_resized(tmp_path):
    img = np.zeros((16, 12, 3), np.uint8)
    img[2:14, :, 0] = 200  # the centred 12x12 square
    out = fit(img, 6, 6)
    assert out.shape == (6, 6, 3) and (out[:, :, 0] == 200).all()
    r = Reader()
    r.open([bag(tmp_path, "big")], mapping(), [6, 6])
    b = read_all(r, 0)
    assert b["image/front"].shape == (mk.FRAMES - 2, 6, 6, 3)
    assert np.array_equal(b["image/front"][0], fit(mk.pixels(0, 2, 16, 12), 6, 6))


def test_a_rosbag2_directory_reads_its_files_in_order(tmp_path):
    path = bag(tmp_path, "dir")
    assert [os.path.basename(f) for f in bag_files(path)] == ["dir_0.mcap", "dir_1.mcap"]
    r = Reader()
    o = r.open([path], mapping(), [8, 8])
    assert o["episodes"][0]["steps"] == mk.FRAMES - 2 and len(o["bags"][0]["files"]) == 2
    b = read_all(r, 0)
    assert np.array_equal(b["image/front"][-1], mk.pixels(0, mk.FRAMES - 1))  # from the second file


def test_errors_name_the_file_topic_field_and_fix(tmp_path):
    good = bag(tmp_path)
    r = Reader()
    cases = [
        (mapping(action={"topic": "/cmd_vell", "fields": ["linear"], "joints": None}), "missing_topic",
         ["no topic /cmd_vell", "/cmd_vel (geometry_msgs/msg/Twist)", "map.toml"]),
        (mapping(action={"topic": "/cmd_vel", "fields": ["linearr"], "joints": None}), "bad_field",
         ["has no field 'linearr'", "its fields: linear, angular", good]),
        (mapping(action={"topic": "/cmd_vel", "fields": ["linear.w"], "joints": None}), "bad_field",
         ["has no field 'linear.w'", "x, y, z"]),
        (mapping(action={"topic": "/cmd_vel", "fields": [], "joints": None}), "bad_field",
         ["name the fields"]),
        (mapping(proprio={"topic": "/joint_states", "fields": [], "joints": ["j9"]}), "bad_field",
         ["no joint 'j9'", "j2, j0, j1"]),
        (mapping(cameras=[{"name": "front", "topic": "/joint_states"}]), "bad_type",
         ["sensor_msgs/msg/JointState", "sensor_msgs/msg/Image"]),
    ]
    for m, kind, needles in cases:
        with pytest.raises(EnvError) as e:
            r.open([good], m, [8, 8])
        assert e.value.kind == kind, e.value.message
        for n in needles:
            assert n in e.value.message, (n, e.value.message)
    with pytest.raises(EnvError) as e:
        r.open([bag(tmp_path, "truncated")], mapping(), [8, 8])
    assert e.value.kind == "truncated" and "mcap recover" in e.value.message and "truncated.mcap" in e.value.message
    not_mcap = tmp_path / "x.mcap"
    not_mcap.write_bytes(b"hello world, no magic")
    with pytest.raises(EnvError) as e:
        r.open([str(not_mcap)], mapping(), [8, 8])
    assert e.value.kind == "not_mcap"
    with pytest.raises(EnvError) as e:
        r.open([str(tmp_path / "nope")], mapping(), [8, 8])
    assert e.value.kind == "not_found"


def test_protocol_round_trip(tmp_path):
    c = Client(module="heetr_env.rosbag")
    try:
        assert c.call({"op": "hello"})[0]["protocol"] == 1
        h, _ = c.call({"op": "open", "bags": [bag(tmp_path)], "mapping": mapping(), "size": [8, 8], "split_gap": None})
        assert h["episodes"][0]["steps"] == mk.FRAMES - 2
        c.call({"op": "start", "index": 0})
        h, b = c.call({"op": "next", "max": 5})
        assert (h["n"], h["done"]) == (5, False)
        assert b["image/front"].shape == (5, 8, 8, 3) and b["action"].shape == (5, 4)
        with pytest.raises(ServerError) as e:
            c.call({"op": "open", "bags": [bag(tmp_path)], "mapping": mapping(cameras=[]), "size": [8, 8]})
        assert e.value.kind == "bad_request"
    finally:
        c.close()
