"""Markdown table of a benches/run_fast_paths_bench.sh log: per point, burn and the PyTorch twin,
median over rounds of each run's median step seconds. Speed ratios: burn / PyTorch > 1 means burn
is faster at that side's (equal) work. Usage: python3 fast_paths_table.py LOG"""
import json
import statistics
import sys

runs = {}
for line in open(sys.argv[1]):
    if line.startswith("{") and '"impl"' in line:
        r = json.loads(line)
        runs.setdefault((r["bench"], r["model"], r["batch"]), {}).setdefault(r["impl"], []).append(r)


def med(rs, k):
    return statistics.median(r[k] for r in rs)


print("| bench | model, batch | encoder inputs, per-window -> fast | burn s, per-window / fast (speedup) "
      "| PyTorch s, per-window / fast (speedup) | burn / PyTorch, per-window | burn / PyTorch, fast | rounds |")
print("|---|---|---|---|---|---|---|---|")
for (bench, model, batch), sides in runs.items():
    b, t = sides.get("burn", []), sides.get("pytorch", [])
    cells = []
    for rs in (b, t):
        cells.append(f"{med(rs, 'per_window_s'):.3f} / {med(rs, 'fast_s'):.3f} "
                     f"(**{med(rs, 'per_window_s') / med(rs, 'fast_s'):.2f}x**)" if rs else "-")
    ratio = [f"{med(t, k) / med(b, k):.2f}" if b and t else "-" for k in ("per_window_s", "fast_s")]
    inputs = f"{b[-1]['inputs_per_window']:,} -> {b[-1]['inputs_fast']:,}" if b else "-"
    if b and t and (b[-1]["inputs_per_window"], b[-1]["inputs_fast"]) != (t[-1]["inputs_per_window"], t[-1]["inputs_fast"]):
        inputs += " (PyTorch: %d -> %d, NOT EQUAL)" % (t[-1]["inputs_per_window"], t[-1]["inputs_fast"])
    print(f"| {bench} | {model}, {batch} | {inputs} | {cells[0]} | {cells[1]} | {ratio[0]} | {ratio[1]} "
          f"| {min(len(b), len(t))} |")
