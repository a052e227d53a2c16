"""Per pretraining draw: val losses and effective rank at each validation step."""
import json, sys, pathlib
root = pathlib.Path(sys.argv[1])
for run in sorted(root.glob("pretrain/*/run")):
    val, rank = {}, {}
    for line in open(run / "metrics.jsonl"):
        r = json.loads(line)
        if r.get("kind") == "val":
            val[r["step"]] = r["losses"]
        elif r.get("kind") == "health":
            rank[r["step"]] = r["effective_rank"]
    last = max(val)
    l = val[last]
    print(f"{run.parent.name:14s} step {last}: ms/action {l.get('ms/action', float('nan')):.4f}"
          f" md/video {l.get('md/video', float('nan')):.5f} ms/video {l.get('ms/video', float('nan')):.5f}"
          f" rank " + "/".join(f"{rank[s]:.1f}" for s in sorted(rank)))
