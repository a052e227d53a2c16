#!/usr/bin/env bash
# Writes the two sweep specs of issue 25's measurement (one per target task, one shared out dir):
# pretrainings hand-set / uniform / suggested-<task> (configs/metaworld/pretrain-heetr-cpu-families.toml
# with its probabilities as set, 0.2 each, or as `heetr data mixture` wrote them), 2 draws each;
# fine-tuned with configs/metaworld/finetune-cpu.toml on the 10 shortest target demos, seeds 0-1;
# evaluated on 20 val starts (final checkpoint, cap 250) -- a choice, so val, never test.
set -euo pipefail
X=${X:-<out>}; DATA=$X/data; R=<repo>
H=${HEETR:-$X/heetr-dfc873e}; PY=$R/.venv/bin/python
FAM=configs/metaworld/pretrain-heetr-cpu-families.toml
PATHS="\"datasets.0.path=$DATA/md-pretrain\", \"datasets.1.path=$DATA/md-pretrain\", \"datasets.2.path=$DATA/md-pretrain\", \"datasets.3.path=$DATA/md-pretrain\", \"datasets.4.path=$DATA/ms-pretrain\", \"train.device=cpu\""
UNIF="\"datasets.0.probability=0.2\", \"datasets.1.probability=0.2\", \"datasets.2.probability=0.2\", \"datasets.3.probability=0.2\", \"datasets.4.probability=0.2\""
# The control: the suggestion's MS share with its MD share split evenly over the four families
# (is it the family the suggestion picks, or only how much MS it keeps?).
declare -A MSM=([door-lock]="0.1203 0.1203 0.1203 0.1202 0.5189" [box-close]="0.125 0.125 0.125 0.125 0.5")
for task in door-lock box-close; do
  read -r a b c d e <<< "${MSM[$task]}"
  MSMSET="\"datasets.0.probability=$a\", \"datasets.1.probability=$b\", \"datasets.2.probability=$c\", \"datasets.3.probability=$d\", \"datasets.4.probability=$e\""
  cat > "$X/mix-$task.toml" <<SPEC
# Written by $X/spec.sh: issue 25's measurement, $task target.
name = "mix-$task"
out = "$X/sweep"
paired = [["suggested", "hand-set"], ["suggested", "uniform"], ["hand-set", "uniform"], ["suggested", "ms-matched"], ["hand-set", "ms-matched"], ["suggested-ms07", "hand-set"]]
heetr = "$H"

[[pretrain]]
name = "hand-set"
config = "$FAM"
set = [$PATHS]

[[pretrain]]
name = "uniform"
config = "$FAM"
set = [$PATHS, $UNIF]

[[pretrain]]
name = "suggested-$task"
config = "$X/suggest-$task.toml"
set = [$PATHS]

[[pretrain]]
name = "suggested-ms07-$task"
config = "$X/suggest-ms07-$task.toml"
set = [$PATHS]

[[pretrain]]
name = "ms-matched-$task"
config = "$FAM"
set = [$PATHS, $MSMSET]

[[method]]
name = "hand-set"
label = "hand-set (MD 0.075 x 4, MS 0.7)"
init = "hand-set"
config = "configs/metaworld/finetune-cpu.toml"
set = ["datasets.0.path=$DATA/target", "train.device=cpu"]

[[method]]
name = "uniform"
label = "uniform (0.2 x 5)"
init = "uniform"
config = "configs/metaworld/finetune-cpu.toml"
set = ["datasets.0.path=$DATA/target", "train.device=cpu"]

[[method]]
name = "suggested"
label = "suggested ($task)"
init = "suggested-$task"
config = "configs/metaworld/finetune-cpu.toml"
set = ["datasets.0.path=$DATA/target", "train.device=cpu"]

[[method]]
name = "ms-matched"
label = "the suggestion's MS share, MD even over the families ($task)"
init = "ms-matched-$task"
config = "configs/metaworld/finetune-cpu.toml"
set = ["datasets.0.path=$DATA/target", "train.device=cpu"]

[[method]]
name = "suggested-ms07"
label = "suggested with MS held at 0.7 ($task)"
init = "suggested-ms07-$task"
config = "configs/metaworld/finetune-cpu.toml"
set = ["datasets.0.path=$DATA/target", "train.device=cpu"]

[grid]
tasks = ["$task-v3"]
demos = [10]
seeds = [0, 1]
methods = ["hand-set", "uniform", "suggested", "ms-matched", "suggested-ms07"]
pretrain_seeds = [0, 1]

[cell]
set = ['datasets.0.filter.tasks=["{task}"]', "datasets.0.filter.shortest={demos}", "train.seed={seed}"]

[eval]
episodes = 20
max_steps = 250
checkpoints = "final"
args = ["--split", "val", "--seed", "{seed}", "--device", "cpu", "--python", "$PY"]
SPEC
done
echo "specs: $X/mix-door-lock.toml $X/mix-box-close.toml"
