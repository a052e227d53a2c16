"""Success rates of the robosuite scripted experts, physics only (no cameras: much faster).

    PYTHONPATH=python .venv/bin/python -m heetr_env.bench_experts --tasks Lift,Stack --episodes 50

Episode i is variation i of the split (default train), stepped until the env's own success check
has held for --hold consecutive steps (as `heetr collect`) or --max-steps actions. Prints one
markdown table row per task: task, episodes, successes, rate, mean length (steps to the first
success, over successful episodes), and the command.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

os.environ.setdefault("MUJOCO_GL", "egl")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--tasks", default="Lift")
    p.add_argument("--episodes", type=int, default=50)
    p.add_argument("--start", type=int, default=0)
    p.add_argument("--split", default="train", choices=["train", "test"])
    p.add_argument("--max-steps", type=int, default=700)
    p.add_argument("--hold", type=int, default=10)
    p.add_argument("-v", "--verbose", action="store_true")
    args = p.parse_args(argv)

    import numpy as np

    from .robosuite_experts import make_expert
    from .suites import robosuite as rs

    rows = []
    for task in [t.strip() for t in args.tasks.split(",") if t.strip()]:
        task = rs.canonical_task(task)
        t0 = time.time()
        env = rs.make_raw(task, [], horizon=args.max_steps + 10)
        expert = make_expert(task, env)
        succ, lens, fails = 0, [], []
        for i in range(args.start, args.start + args.episodes):
            obs = rs.seeded_reset(env, args.split, i)
            expert.reset(obs)
            first, held = None, 0
            for t in range(args.max_steps + 1):
                ok = bool(env._check_success())
                if ok:
                    held += 1
                    first = t if first is None else first
                    if held >= args.hold:
                        break
                else:
                    held = 0
                if t == args.max_steps:
                    break
                obs, _, _, _ = env.step(expert.act(obs))
            if first is not None:
                succ += 1
                lens.append(first)
            else:
                fails.append(i)
            if args.verbose:
                print(f"{task} {i}: {'ok' if first is not None else 'FAIL'} first={first} phase={expert.phase}", file=sys.stderr, flush=True)
        env.close()
        n = args.episodes
        mean_len = float(np.mean(lens)) if lens else float("nan")
        rows.append((task, n, succ, 100.0 * succ / n, mean_len, time.time() - t0, fails))
    print("| task | episodes | success | rate | mean steps to success | wall s | failed variations |")
    print("|---|---|---|---|---|---|---|")
    for task, n, s, r, ml, w, fails in rows:
        print(f"| {task} | {n} | {s} | {r:.0f}% | {ml:.1f} | {w:.0f} | {fails[:10]} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
