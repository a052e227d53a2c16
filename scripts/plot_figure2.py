#!/usr/bin/env python3
"""Draw Figure 2 from `heetr sweep aggregate`'s figure2.json: one panel per target task, success
rate against the number of demos, one curve per method with a band of +- one std over seeds.
Where the evals measured it, a second row shows the action MSE on the expert's trajectories
(lower is better; dashed: a policy that always acts 0).

    .venv/bin/python scripts/plot_figure2.py runs/figure2-cpu/figure2.json --out runs/figure2-cpu/figure2

writes OUT.png and OUT.svg. Needs matplotlib (python/requirements-dev.txt).
"""
import argparse
import json
import os
import tempfile

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("figure_json")
    ap.add_argument("--out", required=True, help="output path without extension")
    a = ap.parse_args()
    with open(a.figure_json) as f:
        fig_data = json.load(f)
    tasks = fig_data["tasks"]
    methods = fig_data["methods"]
    n = len(tasks)
    mse = any(p.get("action_mse_mean") is not None for p in fig_data["points"])
    rows = 2 if mse else 1
    fig, axes = plt.subplots(rows, n, figsize=(max(3.2 * n, 6.0), 3.4 * rows), squeeze=False,
                             sharey="row")
    for ax, task in zip(axes[0], tasks):
        for k, (name, label) in enumerate(methods):
            pts = [p for p in fig_data["points"]
                   if p["task"] == task and p["method"] == name and p["mean"] is not None]
            pts.sort(key=lambda p: p["demos"])
            if not pts:
                continue
            x = [p["demos"] for p in pts]
            m = [p["mean"] for p in pts]
            s = [p["std"] for p in pts]
            c = f"C{k}"
            ax.plot(x, m, marker="o", color=c, label=label)
            ax.fill_between(x, [max(0.0, a - b) for a, b in zip(m, s)],
                            [min(1.0, a + b) for a, b in zip(m, s)], color=c, alpha=0.2)
        ax.set_title(task.removesuffix("-v3"))
        ax.set_xlabel("demos")
        ax.set_xticks(fig_data["demos"])
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("success rate")
    if mse:
        for ax, task in zip(axes[1], tasks):
            zero = {}
            for k, (name, label) in enumerate(methods):
                pts = [p for p in fig_data["points"] if p["task"] == task and p["method"] == name
                       and p.get("action_mse_mean") is not None]
                pts.sort(key=lambda p: p["demos"])
                for p in pts:
                    if p.get("zero_action_mse") is not None:
                        zero[p["demos"]] = p["zero_action_mse"]
                if pts:
                    ax.errorbar([p["demos"] for p in pts], [p["action_mse_mean"] for p in pts],
                                yerr=[p["action_mse_std"] for p in pts], marker="o", capsize=3,
                                color=f"C{k}", label=label)
            if zero:
                xs = sorted(zero)
                ax.plot(xs, [zero[x] for x in xs], "k--", marker="_", label="always 0")
            ax.set_xlabel("demos")
            ax.set_xticks(fig_data["demos"])
            ax.set_ylim(bottom=0.0)
            ax.grid(alpha=0.3)
        axes[1][0].set_ylabel("action MSE on expert trajectories")
        axes[1][-1].legend(fontsize=7, loc="best")
    if axes[0][-1].get_legend_handles_labels()[0]:
        axes[0][-1].legend(fontsize=8, loc="best")
    ns = sorted({p["n"] for p in fig_data["points"]})
    fig.suptitle(f"Meta-World ML45 target tasks: mean +- std over seeds (n = {ns})\n"
                 f"{fig_data['eval_episodes']} eval episodes, {'/'.join(fig_data['checkpoint']) or 'final'} checkpoint",
                 fontsize=9)
    fig.tight_layout()
    d = os.path.dirname(os.path.abspath(a.out))
    os.makedirs(d, exist_ok=True)
    for ext in ("png", "svg"):
        fd, tmp = tempfile.mkstemp(dir=d, suffix="." + ext)
        os.close(fd)
        fig.savefig(tmp, dpi=150)
        os.replace(tmp, f"{a.out}.{ext}")
        print(f"wrote {a.out}.{ext}")


if __name__ == "__main__":
    main()
