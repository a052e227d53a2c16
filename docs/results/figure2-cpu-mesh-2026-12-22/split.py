"""Per cell: fine-tuning vs eval seconds (start from the sweep log, train end = mtime of run/metrics.jsonl, eval end = eval/results.json)."""
import os, re, statistics, sys
from collections import defaultdict
out = sys.argv[1]; start = {}
for l in open(sys.argv[2]):
    m = re.match(r"start\s+(\S+) at (\d+)", l)
    if m: start[m.group(1)] = int(m.group(2))
agg = defaultdict(lambda: ([], []))
for job, t0 in start.items():
    if job.startswith("pretrain"): continue
    c = f"{out}/cells/{job}"
    try:
        t1 = os.path.getmtime(f"{c}/run/metrics.jsonl"); t2 = os.path.getmtime(f"{c}/eval/results.json")
    except FileNotFoundError: continue
    k = job.split(".")[0] + " d" + job.split(".")[2][1:]
    agg[k][0].append(t1 - t0); agg[k][1].append(t2 - t1)
T = E = 0
for k in sorted(agg):
    tr, ev = agg[k]; T += sum(tr); E += sum(ev)
    print(f"{k:22s} n={len(tr):3d} train median {statistics.median(tr):6.1f} s  eval median {statistics.median(ev):6.1f} s")
print(f"all cells: train {T/60:.1f} slot-min, eval {E/60:.1f} slot-min ({100*E/(T+E):.0f} % eval)")
