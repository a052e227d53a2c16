#!/usr/bin/env python3
"""Pooled success and its Wilson 95% interval per task x demos x method of a sweep aggregate.

`heetr sweep aggregate` writes mean +- std over seeds; this adds the pooled count (all seeds'
episodes together) with its Wilson interval, the seed spread (min..max rate) and each seed's rate:

    python3 scripts/pooled_wilson.py OUT/figure2.json [--md OUT/figure2-pooled.md]
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib
import sys


def wilson(k: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    if n == 0:
        return (0.0, 1.0)
    p = k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return (max(0.0, c - h), min(1.0, c + h))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("aggregate", type=pathlib.Path, help="the .json that `heetr sweep aggregate` wrote")
    ap.add_argument("--md", type=pathlib.Path, default=None, help="also write the table here")
    args = ap.parse_args()
    agg = json.loads(args.aggregate.read_text())
    n_ep = agg["eval_episodes"]
    lines = [
        "| task | demos | method | successes (all seeds) | rate | Wilson 95% | per seed | seed spread |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for p in agg["points"]:
        rates = p["rates"]
        k = round(sum(r * n_ep for r in rates))
        n = n_ep * len(rates)
        lo, hi = wilson(k, n)
        per = ", ".join(f"{round(r * n_ep)}/{n_ep}" for r in rates)
        spread = f"{100 * min(rates):.0f}-{100 * max(rates):.0f}%" if rates else "-"
        rate = f"{100 * k / n:.1f}%" if n else "-"
        lines.append(
            f"| {p['task']} | {p['demos']} | {p['label']} | {k}/{n} | {rate} | {100 * lo:.1f}-{100 * hi:.1f}% | {per} | {spread} |"
        )
    text = "\n".join(lines) + "\n"
    print(text, end="")
    if args.md:
        tmp = args.md.with_suffix(args.md.suffix + ".tmp")
        tmp.write_text(text)
        tmp.replace(args.md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
