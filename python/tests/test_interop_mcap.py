"""An episode written by the Rust store, read back with the official Python `mcap` and
`mcap-protobuf-support` readers: the schemas decode and the values are the ones written."""

import os
import pathlib
import subprocess

import pytest

mcap_reader = pytest.importorskip("mcap.reader")
mcap_protobuf = pytest.importorskip("mcap_protobuf.decoder")

REPO = pathlib.Path(__file__).resolve().parents[2]


def pixel(salt, cam, t, i):
    return (salt * 31 + cam * 101 + t * 7 + i // 3) % 251


def value(salt, t, j):
    return salt * 1000.0 + t + j * 0.01


@pytest.fixture(scope="module")
def episode(tmp_path_factory):
    out = tmp_path_factory.mktemp("interop") / "fixture.mcap"
    writer = os.environ.get("HEETR_FIXTURE_WRITER")
    if writer:
        cmd = [writer, str(out)]
    else:
        cmd = ["cargo", "run", "-q", "-p", "heetr-data", "--example", "write_fixture", "--", str(out)]
    subprocess.run(cmd, cwd=REPO, check=True)
    return out


def test_official_reader_decodes_images_vectors_and_metadata(episode):
    with open(episode, "rb") as f:
        reader = mcap_reader.make_reader(f, decoder_factories=[mcap_protobuf.DecoderFactory()])
        summary = reader.get_summary()
        topics = {c.topic: c for c in summary.channels.values()}
        assert set(topics) >= {"/camera/corner/image", "/camera/wrist/image", "/proprio", "/action",
                               "/goal/corner/image"}
        assert topics["/proprio"].metadata["dim"] == "8"
        assert topics["/action"].metadata["names"] == "a0,a1,a2,a3"
        schemas = {s.name for s in summary.schemas.values()}
        assert schemas == {"foxglove.RawImage", "heetr.v1.FloatVector"}

        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        ep = meta["heetr.episode"]
        assert ep["has.video"] == "true" and ep["has.action"] == "true"
        assert ep["num_steps"] == "25" and ep["first_success_step"] == "20"
        assert ep["camera.wrist.shape"] == "32x48x3" and ep["camera.wrist.role"] == "wrist"

        seen = {"corner": 0, "wrist": 0, "proprio": 0, "action": 0}
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            step = message.sequence
            if channel.topic.startswith("/camera/"):
                cam_name = channel.topic.split("/")[2]
                cam = 0 if cam_name == "corner" else 1
                assert decoded.encoding == "rgb8"
                h, w = (84, 84) if cam == 0 else (32, 48)
                assert (decoded.height, decoded.width, decoded.step) == (h, w, w * 3)
                data = decoded.data
                assert len(data) == h * w * 3
                for i in (0, 7, len(data) - 1):
                    assert data[i] == pixel(4, cam, step, i)
                # Timestamps are t0 + step * dt at 20 Hz.
                assert message.log_time == step * 50_000_000
                seen[cam_name] += 1
            elif channel.topic in ("/proprio", "/action"):
                assert decoded.step == step
                sign = 1.0 if channel.topic == "/proprio" else -1.0
                dim = 8 if sign > 0 else 4
                assert len(decoded.data) == dim
                for j in range(dim):
                    assert decoded.data[j] == pytest.approx(sign * value(4, step, j))
                seen[channel.topic[1:]] += 1
            elif channel.topic == "/goal/corner/image":
                assert decoded.data[:4] == bytes([0, 1, 2, 3])
        assert seen == {"corner": 25, "wrist": 25, "proprio": 25, "action": 25}
