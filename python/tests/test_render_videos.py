"""heetr_env.render_videos: Meta-World expert rollouts written as a folder of videos, a folder per
task (the stand-in for a user's videos in docs/IMPORT.md, "Pretrain on your own videos").
Run: .venv/bin/python -m pytest python/tests/test_render_videos.py"""

import os

import numpy as np
import pytest

av = pytest.importorskip("av")
pytest.importorskip("metaworld")

from heetr_env import render_videos  # noqa: E402
from heetr_env.suites import metaworld as mw  # noqa: E402


def frames_of(path):
    with av.open(path) as c:
        s = c.streams.video[0]
        rate = s.average_rate
        return [f.to_ndarray(format="rgb24") for f in c.decode(s)], rate, s.codec_context.name


def test_writes_a_folder_per_task_the_rollouts_frames_and_skips_them_on_a_rerun(tmp_path, capsys):
    out = str(tmp_path / "videos")
    args = [out, "--tasks", "reach,drawer-close-v3", "--episodes", "2", "--max-steps", "6", "--size", "64x48"]
    assert render_videos.main(args + ["--crf", "0"]) == 0
    assert sorted(os.listdir(out)) == ["drawer-close-v3", "reach-v3"]
    assert sorted(os.listdir(os.path.join(out, "reach-v3"))) == ["reach-v3_000.mp4", "reach-v3_001.mp4"]
    frames, rate, codec = frames_of(os.path.join(out, "reach-v3", "reach-v3_001.mp4"))
    # the reset frame and one per action, at the control rate, the size asked for
    assert (len(frames), rate, codec) == (7, 80, "h264")
    assert frames[0].shape == (64, 48, 3)
    # the rollout's own first frame, rendered as the env server does (train variation 1 of
    # reach): in luma (yuv420p halves the chroma) it is nearer that than variation 0's (the goal
    # moved) or drawer-close's
    def luma_error(task, variation):
        env = mw.make(task, ["corner"], 64, 48, 6, {})
        try:
            want = env.reset("train", variation, False)[1]["image/corner"]
        finally:
            env.close()
        y = np.array([0.299, 0.587, 0.114])
        return float(np.abs(frames[0] @ y - want @ y).mean())

    own = luma_error("reach", 1)
    assert own < 2 and own < luma_error("reach", 0) and own < luma_error("drawer-close", 1)
    got = frames[0].astype(np.int16)
    # the expert moves the arm: the last frame is not the first
    assert np.abs(frames[-1].astype(np.int16) - got).mean() > 0.5
    assert not [n for n in os.listdir(os.path.join(out, "reach-v3")) if n.startswith(".")]
    assert "4 videos written, 0 already there" in capsys.readouterr().out

    before = open(os.path.join(out, "reach-v3", "reach-v3_000.mp4"), "rb").read()
    assert render_videos.main(args + ["--crf", "0"]) == 0
    assert "0 videos written, 4 already there" in capsys.readouterr().out
    assert open(os.path.join(out, "reach-v3", "reach-v3_000.mp4"), "rb").read() == before


def test_only_successful_fails_when_the_expert_cannot_finish_and_says_so(tmp_path, capsys):
    # 3 actions are too few for any success: every try fails, nothing is written
    out = str(tmp_path / "v")
    code = render_videos.main([out, "--tasks", "reach", "--episodes", "1", "--max-steps", "3", "--only-successful"])
    assert code == 1
    assert "reach-v3: only 0 of 1 rollouts succeeded in 3 tries" in capsys.readouterr().err
    assert os.listdir(os.path.join(out, "reach-v3")) == []


def test_an_unknown_task_is_one_line(tmp_path, capsys):
    assert render_videos.main([str(tmp_path), "--tasks", "reach,open-the-fridge"]) == 2
    err = capsys.readouterr().err
    assert "render_videos: --tasks: unknown Meta-World task 'open-the-fridge'" in err
