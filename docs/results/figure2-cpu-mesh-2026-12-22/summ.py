"""Times per phase and per method from a figure2.sh log (the sweep's start/done lines)."""
import re, statistics, sys
from collections import defaultdict
log = open(sys.argv[1]).read().splitlines()
done = defaultdict(list); loads = []
for l in log:
    m = re.match(r"done\s+(\S+) in ([\d.]+) s \(load ([\d.]+) ([\d.]+) ([\d.]+)\)", l)
    if m:
        job, s = m.group(1), float(m.group(2)); loads.append(float(m.group(3)))
        kind = job.split(".")[0] if not job.startswith("pretrain") else job
        done[kind].append(s)
tot = 0
for k, v in done.items():
    tot += sum(v)
    print(f"{k:28s} n={len(v):3d} median {statistics.median(v):7.1f} s  min {min(v):6.1f}  max {max(v):6.1f}  sum {sum(v)/60:6.1f} min")
print(f"slot-time {tot/60:.1f} min over {sum(len(v) for v in done.values())} jobs; 1-min load at done: median {statistics.median(loads):.2f}, range {min(loads):.2f}-{max(loads):.2f}")
