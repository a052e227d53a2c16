"""Per pretraining draw: successes of each method (final checkpoint) over seeds x starts x counts."""
import json, sys, pathlib, collections
root = pathlib.Path(sys.argv[1])
def final(v):
    g = [x for x in v["groups"] if "step" in x]
    return max(g, key=lambda x: x["step"]) if len(g) > 1 else v["groups"][0]
succ = collections.defaultdict(dict)  # (method, draw) -> {(demos, seed, var): bool}
for cell in root.glob("cells/*/results.json"):
    m, task, d, p, s = cell.parent.name.split(".")[0], *cell.parent.name.split(".")[1:]
    v = json.load(open(cell))
    for e in final(v)["episodes"]:
        succ[(m, p)][(d, s, e["variation"])] = e["success"]
draws = sorted({p for _, p in succ})
print("| draw | counts | HEETR (no video) | HEETR | HEETR minus no video |")
print("|---|---|---|---|---|")
for p in draws:
    a, b = succ.get(("heetr", p), {}), succ.get(("no-video", p), {})
    for counts in (["d5"], ["d10"], ["d5", "d10"]):
        keys = [k for k in a if k in b and k[0] in counts]
        if not keys:
            continue
        sa, sb = sum(a[k] for k in keys), sum(b[k] for k in keys)
        print(f"| {p} | {'+'.join(c[1:] for c in counts)} | {sb}/{len(keys)} | {sa}/{len(keys)} | {100*(sa-sb)/len(keys):+.1f} pp |")
