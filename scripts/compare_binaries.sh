#!/usr/bin/env bash
# Old vs new heetr binary on the README's and the tests' commands, for a change that must not
# change behaviour (a refactor): same exit codes, same stdout (timings masked), same episode and
# results files byte for byte, the same metrics (timing fields dropped) and checkpoint tensors.
#   OLD=path/to/old/heetr NEW=path/to/new/heetr scripts/compare_binaries.sh
# Both must be release builds that find this checkout's python/ and .venv (run from the repo).
# Writes under target/compare/; prints one line per command or file.
set -uo pipefail
cd "$(dirname "$0")/.."
: "${OLD:?set OLD to the old heetr binary}" "${NEW:?set NEW to the new heetr binary}"
W=$PWD/target/compare; rm -rf "$W"; mkdir -p "$W"
mask() { sed -E "s/[0-9]+(\.[0-9]+)? ?(s|ms|steps\/s|windows\/s|MB|MiB|KiB)\b/<T>/g; s/[0-9.]+% of step time/<T>% of step time/g; s/\[[0-9:]+\]//g; s#$W/(old|new)#<W>#g"; }
run() { # tag cmd...
  local tag=$1; shift
  for v in old new; do
    local H=$OLD; [ $v = new ] && H=$NEW
    local args=("${@//@W@/$W/$v}")
    "$H" "${args[@]}" > $W/$tag.$v.out 2> $W/$tag.$v.err; echo $? > $W/$tag.$v.rc
  done
  local same=yes
  cmp -s $W/$tag.old.rc $W/$tag.new.rc || same="NO (exit $(cat $W/$tag.old.rc) vs $(cat $W/$tag.new.rc))"
  diff <(mask < $W/$tag.old.out) <(mask < $W/$tag.new.out) > $W/$tag.diff || same="NO (stdout differs, $W/$tag.diff)"
  echo "$tag: exit $(cat $W/$tag.new.rc), same: $same"
}
mkdir -p "$W/old" "$W/new"
run collect-mw collect metaworld --tasks door-lock --episodes 2 --max-steps 60 --resolution 32 --out @W@/mw
run collect-md collect metaworld --tasks reach --episodes 2 --max-steps 30 --resolution 32 --modalities video --out @W@/md
run collect-bad-mod collect metaworld --tasks door-lock --modalities video,depth --out @W@/x
run collect-bad-task collect metaworld --tasks no-such-task --out @W@/x
run collect-rerun collect metaworld --tasks door-lock --episodes 2 --max-steps 60 --resolution 32 --out @W@/mw
run data-info data info @W@/mw
run data-validate data validate @W@/mw
run eval-expert eval --policy expert --task door-lock --episodes 2 --max-steps 60 --resolution 32 --workers 2 --out @W@/ev-expert
run eval-stack eval --policy expert --task Stack --episodes 1 --out @W@/ev-stack
echo "== episode files (bytes)"
for f in $(cd $W/old && find mw md -name '*.mcap' | sort); do cmp -s $W/old/$f $W/new/$f && echo "same $f" || echo "DIFFERENT $f"; done
echo "== eval results.json (timings none)"
cmp -s $W/old/ev-expert/results.json $W/new/ev-expert/results.json && echo same results.json || diff $W/old/ev-expert/results.json $W/new/ev-expert/results.json | head
echo "== pretrain + finetune + eval of a checkpoint"
run collect-84 collect metaworld --tasks door-lock --episodes 3 --max-steps 60 --out @W@/mw84
run pretrain pretrain --config configs/metaworld/pretrain-no-video-tiny.toml --set datasets.0.path=@W@/mw84 --set train.steps=6 --set train.checkpoint_every=3 --set train.validate_every=3 --set train.health_every=3 --out @W@/pre
run pretrain-again pretrain --config configs/metaworld/pretrain-no-video-tiny.toml --set datasets.0.path=@W@/mw84 --set train.steps=6 --out @W@/pre
run pretrain-resume pretrain --out @W@/pre --resume
run finetune finetune --config configs/metaworld/finetune-tiny.toml --init @W@/pre --set datasets.0.path=@W@/mw84 --set train.steps=4 --out @W@/ft
run eval-ckpt eval --checkpoint @W@/ft --task door-lock --episodes 2 --max-steps 30 --workers 2 --out @W@/ev-ckpt
drop='del(.windows_per_s, .data_s, .model_s)'
for f in pre/metrics.jsonl ft/metrics.jsonl; do
  diff <(jq -c "$drop" $W/old/$f) <(jq -c "$drop" $W/new/$f) > /dev/null && echo "same $f (timings dropped)" || echo "DIFFERENT $f"
done
# Text files name the output directory; checkpoints' safetensors headers hold burn's per-process
# random parameter ids and a HashMap-ordered metadata block: compare those by their tensors.
for f in $(cd "$W/old" && find pre ft -name 'state.json' -o -name 'data.json' -o -name 'config.toml' | sort); do
  diff -q <(sed "s#$W/old#<W>#g" "$W/old/$f") <(sed "s#$W/new#<W>#g" "$W/new/$f") > /dev/null \
    && echo "same $f (output path masked)" || echo "DIFFERENT $f"
done
python3 - "$W" <<'PY'
import json, pathlib, struct, sys
w = pathlib.Path(sys.argv[1])
def tensors(p):
    b = p.read_bytes(); n = struct.unpack("<Q", b[:8])[0]; h = json.loads(b[8:8 + n]); h.pop("__metadata__", None)
    return {k: (v["dtype"], v["shape"], b[8 + n + v["data_offsets"][0]:8 + n + v["data_offsets"][1]]) for k, v in h.items()}
for p in sorted((w / "old").glob("*/checkpoints/*/model.safetensors")):
    rel = p.relative_to(w / "old")
    same = tensors(p) == tensors(w / "new" / rel)
    print(("same" if same else "DIFFERENT"), rel, "(tensors)")
PY
python3 - "$W" <<'PY'
import json, sys
w = sys.argv[1]
a, b = (json.load(open(f"{w}/{v}/ev-ckpt/results.json")) for v in ("old", "new"))
for r in (a, b):
    for g in r["groups"]:
        g.pop("checkpoint", None)
print("same eval-ckpt results.json (paths dropped)" if a == b else "DIFFERENT eval-ckpt results.json")
PY
