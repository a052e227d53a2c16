"""Speedup of NEW over OLD from benches/ab_bench.sh logs: per round and the median, per step."""
import collections
import json
import statistics
import sys

rounds = collections.defaultdict(lambda: collections.defaultdict(dict))
for path in sys.argv[1:]:
    for line in open(path):
        r = json.loads(line)
        if r["mode"] == "train":
            step, value, higher_better = f"train {r['model']} (windows/s)", r["windows_per_s"], True
        else:
            step, value, higher_better = f"eval step, cache={r['cache']} (ms)", r["ms_per_step"], False
        key = (path, r.get("order", "old new"), r["round"])
        rounds[step][key][r["side"]] = (value, higher_better)
for step, by_round in rounds.items():
    old, new, speedup = [], [], []
    for key in sorted(by_round):
        sides = by_round[key]
        if "old" in sides and "new" in sides:
            (o, higher_better), (n, _) = sides["old"], sides["new"]
            old.append(o)
            new.append(n)
            speedup.append(n / o if higher_better else o / n)
    print(f"{step}: old {statistics.median(old):.3f}, new {statistics.median(new):.3f}, "
          f"new/old per round {[round(x, 2) for x in speedup]}, median {statistics.median(speedup):.2f}")
