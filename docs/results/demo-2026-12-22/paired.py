#!/usr/bin/env python3
"""Paired comparison of two recipes evaluated on the same starts with the same seeds.

    python3 paired.py EVAL_DIR A_PREFIX B_PREFIX SEEDS [CAP]

reads EVAL_DIR/{A,B}-s{seed}-val/results.json (or the committed copies, eval/{A,B}-s{seed}-val.json), pairs episodes on (seed, variation), and prints
A's and B's successes, the difference B - A with a two-level bootstrap 95 % interval (seeds, then
starts within a seed; 10,000 resamples, RNG seed 0) and McNemar's exact p. CAP: count a success
only if its hold ended by step CAP (the 250-step figure from a 500-step eval).
"""
import json
import math
import os
import random
import sys


def successes(path, cap):
    if not os.path.exists(path):
        path = path.replace("/results.json", ".json")
    r = json.load(open(path))
    hold = r["success_hold"]
    return {
        e["variation"]: bool(e["success"]) and (cap is None or e["first_success"] + hold - 1 <= cap)
        for e in r["groups"][0]["episodes"]
    }


def main():
    d, a, b, seeds = sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4].split(",")
    cap = int(sys.argv[5]) if len(sys.argv) > 5 else None
    pairs = {}
    for s in seeds:
        sa = successes(f"{d}/{a}-s{s}-val/results.json", cap)
        sb = successes(f"{d}/{b}-s{s}-val/results.json", cap)
        assert sa.keys() == sb.keys(), f"seed {s}: different starts"
        pairs[s] = [(sa[v], sb[v]) for v in sorted(sa)]
    units = [p for ps in pairs.values() for p in ps]
    n = len(units)
    na, nb = sum(x for x, _ in units), sum(y for _, y in units)
    only_a = sum(x and not y for x, y in units)
    only_b = sum(y and not x for x, y in units)
    k, m = min(only_a, only_b), only_a + only_b
    p = min(1.0, 2 * sum(math.comb(m, i) for i in range(k + 1)) / 2**m) if m else 1.0
    rng = random.Random(0)
    diffs = []
    for _ in range(10000):
        tot = cnt = 0
        for s in rng.choices(seeds, k=len(seeds)):
            ps = pairs[s]
            for x, y in rng.choices(ps, k=len(ps)):
                tot += y - x
                cnt += 1
        diffs.append(100 * tot / cnt)
    diffs.sort()
    lo, hi = diffs[249], diffs[9749]
    per_seed = ", ".join(f"s{s} {sum(x for x, _ in ps)}/{sum(y for _, y in ps)}" for s, ps in pairs.items())
    print(f"{a}: {na}/{n}  {b}: {nb}/{n}  ({per_seed})  {b} - {a}: {100 * (nb - na) / n:+.1f} pp, "
          f"bootstrap 95 % {lo:+.1f} to {hi:+.1f}, McNemar p = {p:.3g} ({only_a} only {a}, {only_b} only {b})"
          + (f", cap {cap}" if cap else ""))


if __name__ == "__main__":
    main()
