#!/usr/bin/env bash
# A single-node Slurm on localhost from Debian's packages, without systemd (recipe:
# shared/reference/slurm-facts.md). Used by CI (.ci/run) before the suite, and by hand:
#
#   scripts/setup_slurm.sh          # install (root, apt) + start munged, slurmctld, slurmd
#   scripts/setup_slurm.sh stop     # stop them by the PIDs recorded at start
#
# State lives in $HEETR_SLURM_DIR (default /tmp/heetr-slurm): slurm.conf, logs, and `env`, a file
# to source that sets SLURM_CONF and the daemons' PIDs (MUNGE_PID, CTLD_PID, SLURMD_PID).
# scripts/test_slurm.sh uses the cluster this starts and skips, saying so, when there is none.
set -euo pipefail
W=${HEETR_SLURM_DIR:-/tmp/heetr-slurm}
ENVF=$W/env

stop() {
  [ -f "$ENVF" ] || { echo "setup_slurm: no $ENVF, nothing to stop"; return 0; }
  # shellcheck disable=SC1090
  . "$ENVF"
  for p in "${SLURMD_PID:-}" "${CTLD_PID:-}"; do [ -n "$p" ] && kill -TERM "$p" 2>/dev/null || true; done
  for p in "${SLURMD_PID:-}" "${CTLD_PID:-}"; do
    [ -n "$p" ] && timeout 20 bash -c "while kill -0 $p 2>/dev/null; do sleep 0.2; done" || true
  done
  if [ -n "${MUNGE_PID:-}" ] && [ "${MUNGE_OURS:-0}" = 1 ]; then
    kill -TERM "$MUNGE_PID" 2>/dev/null || true
    timeout 10 bash -c "while kill -0 $MUNGE_PID 2>/dev/null; do sleep 0.1; done" || true
  fi
  rm -f "$ENVF"
  echo "setup_slurm: stopped slurmd ${SLURMD_PID:-?}, slurmctld ${CTLD_PID:-?}"
}

if [ "${1:-}" = stop ]; then stop; exit 0; fi
if [ "$(id -u)" != 0 ]; then
  echo "setup_slurm: not root, cannot install or start Slurm; the Slurm test will skip" >&2
  exit 0
fi
if [ -f "$ENVF" ]; then
  # shellcheck disable=SC1090
  . "$ENVF"
  if kill -0 "${CTLD_PID:-0}" 2>/dev/null && kill -0 "${SLURMD_PID:-0}" 2>/dev/null; then
    echo "setup_slurm: already running (slurmctld $CTLD_PID, slurmd $SLURMD_PID; $ENVF)"; exit 0
  fi
  stop
fi

export DEBIAN_FRONTEND=noninteractive
if ! command -v slurmctld >/dev/null || ! command -v slurmd >/dev/null || ! command -v sbatch >/dev/null \
   || ! command -v munged >/dev/null; then
  apt-get update -qq
  apt-get install -y -qq --no-install-recommends slurmctld slurmd slurm-client munge >/dev/null
fi

rm -rf "$W"; mkdir -p "$W"/{state,spool}
NCPU=$(nproc)
cat > "$W/slurm.conf" <<CONF
ClusterName=heetr-ci
SlurmctldHost=localhost
SlurmUser=root
AuthType=auth/munge
MpiDefault=none
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
SchedulerType=sched/backfill
SchedulerParameters=sched_min_interval=0,batch_sched_delay=0
ReturnToService=2
MailProg=/bin/true
StateSaveLocation=$W/state
SlurmdSpoolDir=$W/spool
SlurmctldPidFile=$W/slurmctld.pid
SlurmdPidFile=$W/slurmd.pid
SlurmctldLogFile=$W/slurmctld.log
SlurmdLogFile=$W/slurmd.log
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
NodeName=localhost CPUs=$NCPU State=UNKNOWN
PartitionName=debug Nodes=ALL Default=YES MaxTime=60 State=UP
CONF
export SLURM_CONF=$W/slurm.conf

MUNGE_OURS=0
if [ -s /run/munge/munged.pid ] && kill -0 "$(cat /run/munge/munged.pid)" 2>/dev/null; then
  MUNGE_PID=$(cat /run/munge/munged.pid)        # someone else's munged: use it, leave it running
else
  [ -s /etc/munge/munge.key ] || mungekey --create
  install -d -o munge -g munge -m 0755 /run/munge
  runuser -u munge -- /usr/sbin/munged
  MUNGE_PID=$(cat /run/munge/munged.pid); MUNGE_OURS=1
fi
# -D keeps them in the foreground; setsid + nohup detaches them from this script, which exits.
setsid nohup slurmctld -D >"$W/slurmctld.out" 2>&1 < /dev/null & CTLD_PID=$!
setsid nohup slurmd -D -N localhost >"$W/slurmd.out" 2>&1 < /dev/null & SLURMD_PID=$!
cat > "$ENVF" <<ENV
export SLURM_CONF=$W/slurm.conf
MUNGE_PID=$MUNGE_PID
MUNGE_OURS=$MUNGE_OURS
CTLD_PID=$CTLD_PID
SLURMD_PID=$SLURMD_PID
ENV
if ! timeout 60 bash -c 'until sinfo -h -o %T 2>/dev/null | grep -qx idle; do sleep 0.5; done'; then
  echo "setup_slurm: the node did not become idle; logs in $W" >&2
  tail -5 "$W"/slurmctld.log "$W"/slurmd.log >&2 || true
  stop; exit 1
fi
echo "setup_slurm: single-node Slurm up (slurmctld $CTLD_PID, slurmd $SLURMD_PID, $NCPU CPUs); source $ENVF"
