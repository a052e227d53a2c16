import json, glob, os, sys
# python3 summ.py EVAL_DIR: one line per eval (successes, those within 250 steps, action MSE, first-success steps)
for f in sorted(glob.glob(sys.argv[1] + '/*.json')):
    d = json.load(open(f)); g = d['groups'][0]; eps = g['episodes']
    hold = d['success_hold']
    s250 = sum(1 for e in eps if e['success'] and e['first_success'] is not None and e['first_success'] + hold - 1 <= 250)
    fs = sorted(e['first_success'] for e in eps if e['success'])
    print(f"{f.split('/')[-1][:-5]:14s} cap {d['max_steps']}: {g['successes']}/{g['episodes_run']}  by 250: {s250}  mse {g['expert_state_action_mse']:.4f}  first_success {fs}")
