"""Median over rounds of benches/run_core_bench.sh's JSON lines, as a markdown table with each
side's ratio to PyTorch. Usage: python3 benches/core_table.py LOG [LOG ...]"""
import json
import statistics
import sys
from collections import defaultdict

rows = defaultdict(list)  # (row name, side) -> values
for path in sys.argv[1:]:
    for line in open(path):
        if not line.startswith("{"):
            continue
        r = json.loads(line)
        if r["mode"] == "train":
            key = (f"{r['model']}, batch {r['batch']}, train step (windows/s)", r["side"])
            rows[key].append(r["windows_per_s"])
        else:
            cache = "with" if r["cache"] else "without"
            key = (f"paper, eval control step {cache} the frame cache (ms)", r["side"])
            rows[key].append(r["ms_per_step"])

sides = [s for s in ("heetr", "burn", "base", "pytorch") if any(k[1] == s for k in rows)]
names = list(dict.fromkeys(k[0] for k in rows))
print("| | " + " | ".join(sides) + " | " + " | ".join(f"{s} / pytorch" for s in sides[:-1]) + " | rounds |")
print("|---" * (2 * len(sides) + 1) + "|")
for name in names:
    med = {s: statistics.median(rows[(name, s)]) for s in sides if rows.get((name, s))}
    faster = (lambda a, b: a / b) if "windows" in name else (lambda a, b: b / a)
    cells = [f"{med[s]:.3g}" if s in med else "" for s in sides]
    ratios = [f"**{faster(med[s], med['pytorch']):.2f}x**" if s in med and "pytorch" in med else "" for s in sides[:-1]]
    n = len(rows[(name, sides[0])])
    print(f"| {name} | " + " | ".join(cells) + " | " + " | ".join(ratios) + f" | {n} |")
