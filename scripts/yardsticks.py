#!/usr/bin/env python3
"""Yardsticks that cost nothing, for an action MSE to be read against.

Fits three policies that look at no image on the training demos of one task and scores them on
held-out expert demos of the same task (e.g. collected with `heetr collect metaworld --split test`),
with actions clamped to [-1, 1] as `heetr eval` clamps them:

  always 0        acts 0
  mean action     the mean action of the training demos
  linear proprio  least squares (with a bias) from the step's proprio vector to the action

    .venv/bin/python scripts/yardsticks.py --train data/metaworld/target --test data/test-demos \
        --task door-lock-v3 --shortest 10 [--json out.json]

The training set is chosen as `filter = { tasks = [T], shortest = N }` chooses it (the N shortest
episodes of the task, ties by file name). Reads the MCAP episodes with the official `mcap` reader.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys

import numpy as np
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory


def episode(path: pathlib.Path) -> tuple[dict, np.ndarray, np.ndarray]:
    """(metadata, proprio [T, P], action [T, A]) of one episode file."""
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        meta = {m.name: m.metadata for m in reader.iter_metadata()}.get("heetr.episode", {})
        rows: dict[str, dict[int, list[float]]] = {"/proprio": {}, "/action": {}}
        for _, channel, _, decoded in reader.iter_decoded_messages(topics=list(rows)):
            rows[channel.topic][decoded.step] = list(decoded.data)
    if not rows["/action"] or not rows["/proprio"]:
        raise SystemExit(f"{path}: no /action or /proprio channel (a video-only episode?)")
    steps = sorted(rows["/action"])
    return (
        meta,
        np.array([rows["/proprio"][t] for t in steps], dtype=np.float64),
        np.array([rows["/action"][t] for t in steps], dtype=np.float64),
    )


def load(directory: pathlib.Path, task: str) -> list[tuple[str, int, np.ndarray, np.ndarray]]:
    out = []
    for p in sorted(directory.glob("*.mcap")):
        meta, prop, act = episode(p)
        if meta.get("task") == task:
            out.append((p.name, len(act), prop, act))
    if not out:
        raise SystemExit(f"{directory}: no episode of task {task}")
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--train", type=pathlib.Path, required=True, help="dataset dir of the training demos")
    ap.add_argument("--test", type=pathlib.Path, required=True, help="dataset dir of held-out expert demos")
    ap.add_argument("--task", required=True, help="task name as stored, e.g. door-lock-v3")
    ap.add_argument("--shortest", type=int, default=None, help="train on the N shortest episodes")
    ap.add_argument("--json", type=pathlib.Path, default=None, help="also write the numbers here")
    args = ap.parse_args()

    train = load(args.train, args.task)
    if args.shortest is not None:
        train = sorted(train, key=lambda e: (e[1], e[0]))[: args.shortest]
    test = load(args.test, args.task)
    p_tr = np.concatenate([e[2] for e in train])
    a_tr = np.concatenate([e[3] for e in train])
    p_te = np.concatenate([e[2] for e in test])
    a_te = np.clip(np.concatenate([e[3] for e in test]), -1, 1)

    x_tr = np.hstack([p_tr, np.ones((len(p_tr), 1))])
    w, *_ = np.linalg.lstsq(x_tr, a_tr, rcond=None)
    preds = {
        "always 0": np.zeros_like(a_te),
        "mean action": np.broadcast_to(a_tr.mean(0), a_te.shape),
        "linear proprio": np.hstack([p_te, np.ones((len(p_te), 1))]) @ w,
    }
    mse = {k: float(np.mean((np.clip(v, -1, 1) - a_te) ** 2)) for k, v in preds.items()}
    report = {
        "task": args.task,
        "train": {"dir": str(args.train), "episodes": [e[0] for e in train], "steps": int(len(a_tr))},
        "test": {"dir": str(args.test), "episodes": [e[0] for e in test], "steps": int(len(a_te))},
        "action_mse": mse,
    }
    print(f"{args.task}: fit on {len(train)} episodes ({len(a_tr)} steps), scored on {len(test)} held-out ({len(a_te)} steps)")
    for k, v in mse.items():
        print(f"  {k:<15} action MSE {v:.4f}")
    if args.json:
        tmp = args.json.with_suffix(args.json.suffix + ".tmp")
        tmp.write_text(json.dumps(report, indent=2) + "\n")
        tmp.replace(args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
