"""The three splits of starts (train for demos, val for choices, test for reported numbers) are
disjoint: by construction (separate seed streams) and here, on the starts themselves."""

import pickle

import numpy as np
import pytest

from heetr_env.suites import EnvError

FIGURE2_TASKS = ["door-lock-v3", "door-unlock-v3", "hand-insert-v3", "bin-picking-v3", "box-close-v3"]


@pytest.mark.parametrize("task", FIGURE2_TASKS)
def test_metaworld_train_val_test_are_disjoint(task):
    from heetr_env.suites.metaworld import variation_tasks

    starts = {
        split: [tuple(pickle.loads(t.data)["rand_vec"]) for t in variation_tasks(task, split, 100)[:100]]
        for split in ("train", "val", "test")
    }
    for split, s in starts.items():
        assert len(set(s)) == 100, f"{task} {split}: repeated starts"
    for a, b in (("train", "val"), ("train", "test"), ("val", "test")):
        assert not set(starts[a]) & set(starts[b]), f"{task}: {a} and {b} share a start"


def test_metaworld_val_is_its_own_stream():
    from heetr_env.suites.metaworld import SPLIT_SEEDS, variation_tasks

    assert len(set(SPLIT_SEEDS.values())) == 3
    a = variation_tasks("door-lock-v3", "val", 50)[7]
    b = variation_tasks("door-lock-v3", "val", 50)[7]
    assert np.array_equal(pickle.loads(a.data)["rand_vec"], pickle.loads(b.data)["rand_vec"])
    with pytest.raises(EnvError, match="'train', 'val' or 'test'"):
        variation_tasks("door-lock-v3", "validation", 1)


def test_robosuite_val_is_its_own_seed_stream():
    # pure numpy: the same seeds the suite writes into robosuite's generator
    from heetr_env.suites.robosuite import SPLIT_KEYS, variation_seed

    assert sorted(SPLIT_KEYS.values()) == [0, 1, 2]
    draws = {
        s: {tuple(np.random.default_rng(variation_seed(s, i)).random(4)) for i in range(200)}
        for s in ("train", "val", "test")
    }
    assert draws["train"].isdisjoint(draws["val"]) and draws["val"].isdisjoint(draws["test"])
    assert draws["train"].isdisjoint(draws["test"])
