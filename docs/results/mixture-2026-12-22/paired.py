#!/usr/bin/env python3
"""Issue 25's measurement: paired comparisons of the pretraining mixtures, per task and pooled.

    python3 paired.py SWEEP_OUT [--cap N]

reads SWEEP_OUT/cells/<method>.<task>.d10.p<draw>.s<seed>/results.json (or the committed copies
SWEEP_OUT/<id>.json), pairs episodes on (task, draw, seed, variation) and prints per method its
successes and for each pair B - A the difference, a bootstrap 95 % interval (resampling the
draws, then the seeds within a draw, then the starts, per task; 10,000 resamples, RNG seed 0)
and McNemar's exact p.
"""
import glob
import json
import math
import os
import random
import re
import sys

PAIRS = [("hand-set", "suggested"), ("uniform", "suggested"), ("uniform", "hand-set"), ("ms-matched", "suggested"), ("ms-matched", "hand-set"), ("hand-set", "suggested-ms07"), ("suggested", "suggested-ms07")]


def load(out):
    cells = {}
    paths = glob.glob(f"{out}/cells/*/results.json") or glob.glob(f"{out}/*.json")
    for p in paths:
        cid = os.path.basename(os.path.dirname(p)) if p.endswith("/results.json") else os.path.basename(p)[:-5]
        m = re.fullmatch(r"([\w-]+)\.([\w-]+)\.d(\d+)\.p(\d+)\.s(\d+)", cid)
        if not m:
            continue
        method, task, _, draw, seed = m.groups()
        r = json.load(open(p))
        eps = r["groups"][0]["episodes"]
        cells[(method, task, int(draw), int(seed))] = {e["variation"]: bool(e["success"]) for e in eps}
    return cells


def mcnemar(units):
    a = sum(x and not y for x, y in units)
    b = sum(y and not x for x, y in units)
    k, m = min(a, b), a + b
    return (min(1.0, 2 * sum(math.comb(m, i) for i in range(k + 1)) / 2**m) if m else 1.0), a, b


def boot(tree, rng, n=10000):
    """tree: task -> draw -> seed -> [(x, y)]; resample draws, seeds, starts within each task."""
    diffs = []
    for _ in range(n):
        tot = cnt = 0
        for draws in tree.values():
            for d in rng.choices(list(draws), k=len(draws)):
                seeds = draws[d]
                for s in rng.choices(list(seeds), k=len(seeds)):
                    for x, y in rng.choices(seeds[s], k=len(seeds[s])):
                        tot += y - x
                        cnt += 1
        diffs.append(100 * tot / cnt)
    diffs.sort()
    return diffs[int(0.025 * n)], diffs[int(0.975 * n) - 1]


def main():
    out = sys.argv[1]
    cells = load(out)
    tasks = sorted({k[1] for k in cells})
    methods = sorted({k[0] for k in cells})
    for t in tasks + ["pooled"]:
        ts = tasks if t == "pooled" else [t]
        print(f"## {t}")
        for m in methods:
            got = [v for k, c in cells.items() if k[0] == m and k[1] in ts for v in c.values()]
            per = ", ".join(f"{tt.removesuffix('-v3') + ' ' if len(ts) > 1 else ''}p{d}s{s} {sum(c.values())}/{len(c)}"
                            for (mm, tt, d, s), c in sorted(cells.items()) if mm == m and tt in ts)
            print(f"{m}: {sum(got)}/{len(got)} ({per})")
        for a, b in PAIRS:
            tree, units = {}, []
            for (m, task, d, s), ca in sorted(cells.items()):
                if m != a or task not in ts or (b, task, d, s) not in cells:
                    continue
                cb = cells[(b, task, d, s)]
                assert ca.keys() == cb.keys(), f"{a} vs {b} {task} p{d} s{s}: different starts"
                us = [(ca[v], cb[v]) for v in sorted(ca)]
                tree.setdefault(task, {}).setdefault(d, {})[s] = us
                units += us
            if not units:
                continue
            lo, hi = boot(tree, random.Random(0))
            p, only_a, only_b = mcnemar(units)
            diff = 100 * (sum(y for _, y in units) - sum(x for x, _ in units)) / len(units)
            print(f"{b} - {a}: {diff:+.1f} pp over {len(units)} paired episodes, bootstrap 95 % "
                  f"{lo:+.1f} to {hi:+.1f}, McNemar p = {p:.3g} ({only_a} only {a}, {only_b} only {b})")
        print()


if __name__ == "__main__":
    main()
