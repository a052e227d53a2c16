"""Markdown table of benches/run_fast_paths_bench.sh logs: per point and log, burn and the PyTorch
twin, the median over the log's rounds of each run's step seconds (per-window / fast), and the
speed ratio burn / PyTorch (PyTorch's seconds over burn's: above 1, burn is faster at that side's
equal work). Several logs (separate runs of the command) give one row each per point.
Usage: python3 fast_paths_table.py LOG [LOG...]"""
import json
import statistics
import sys

points = {}  # (bench, model, batch) -> per log: impl -> [summary lines]
for n, path in enumerate(sys.argv[1:]):
    for line in open(path):
        if line.startswith("{") and '"impl"' in line:
            r = json.loads(line)
            key = (r["bench"], r["model"], r["batch"])
            points.setdefault(key, {}).setdefault(n, {}).setdefault(r["impl"], []).append(r)


def med(rs, k):
    return statistics.median(r[k] for r in rs)


def side(rs):
    if not rs:
        return "-"
    pw, f = med(rs, "per_window_s"), med(rs, "fast_s")
    return f"{pw:.2f} / {f:.2f} (**{pw / f:.2f}x**)"


print("| bench | model, batch | encoder inputs, per-window -> fast | run | burn s | PyTorch s "
      "| burn / PyTorch, per-window | burn / PyTorch, fast |")
print("|---|---|---|---|---|---|---|---|")
for (bench, model, batch), logs in points.items():
    for n, sides in sorted(logs.items()):
        b, t = sides.get("burn", []), sides.get("pytorch", [])
        ratio = [f"{med(t, k) / med(b, k):.2f}" if b and t else "-" for k in ("per_window_s", "fast_s")]
        first = b or t
        inputs = f"{first[-1]['inputs_per_window']:,} -> {first[-1]['inputs_fast']:,}"
        if b and t and [b[-1][k] for k in ("inputs_per_window", "inputs_fast")] != \
                [t[-1][k] for k in ("inputs_per_window", "inputs_fast")]:
            inputs += " (NOT EQUAL: PyTorch %d -> %d)" % (t[-1]["inputs_per_window"], t[-1]["inputs_fast"])
        print(f"| {bench} | {model}, {batch} | {inputs} | {n + 1} | {side(b)} | {side(t)} | {ratio[0]} "
              f"| {ratio[1]} |")
