"""The val recheck of the fine-tuning's step count: per method, successes at step 1500 vs 2000 on
val starts 0..9 (the same starts and seeds), per task and pooled; a paired two-level bootstrap
(cells, i.e. demo count x seed, then their starts)."""
import glob, json, os, random, sys
from collections import defaultdict
V = sys.argv[1]
units = defaultdict(list)  # (method, task) -> list of (cell, start, s1500, s2000)
for f in sorted(glob.glob(f"{V}/*/results.json") + glob.glob(f"{V}/results/*.json")):
    cell = os.path.basename(os.path.dirname(f)) if f.endswith("/results.json") else os.path.basename(f)[:-5]; m, task = cell.split(".")[0], cell.split(".")[1]
    r = json.load(open(f)); by = {}
    for g in r["groups"]:
        by[g["step"]] = {e["index"]: e["success"] for e in g["episodes"]}
    assert set(by) == {1500, 2000}, (f, by.keys())
    for i in sorted(by[2000]):
        units[(m, task)].append((cell, i, by[1500][i], by[2000][i]))
def boot(us, n=10000, seed=0):
    rng = random.Random(seed); cells = sorted({u[0] for u in us}); per = defaultdict(list)
    for u in us: per[u[0]].append(u)
    ds = []
    for _ in range(n):
        tot = cnt = 0
        for c in (rng.choice(cells) for _ in cells):
            for u in (rng.choice(per[c]) for _ in per[c]):
                tot += u[3] - u[2]; cnt += 1
        ds.append(100 * tot / cnt)
    ds.sort(); return ds[int(0.025 * n)], ds[int(0.975 * n)]
for m in ["no-video", "heetr"]:
    allu = []
    for t in ["door-lock-v3", "box-close-v3"]:
        us = units[(m, t)]; allu += us
        a, b = sum(u[2] for u in us), sum(u[3] for u in us)
        lo, hi = boot(us)
        print(f"{m:9s} {t:13s} step 1500 {a:3d}/{len(us)}  step 2000 {b:3d}/{len(us)}  2000-1500 {100*(b-a)/len(us):+5.1f} pp ({lo:+.1f} to {hi:+.1f})")
    a, b = sum(u[2] for u in allu), sum(u[3] for u in allu); lo, hi = boot(allu)
    print(f"{m:9s} {'both':13s} step 1500 {a:3d}/{len(allu)}  step 2000 {b:3d}/{len(allu)}  2000-1500 {100*(b-a)/len(allu):+5.1f} pp ({lo:+.1f} to {hi:+.1f})")
