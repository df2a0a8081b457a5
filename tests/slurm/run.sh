#!/usr/bin/env bash
# The scale-out path for real: starts a single-node Slurm (munged, slurmctld, slurmd with a
# generated slurm.conf under a temporary folder), submits docs/slurm_batch.sh as an
# `sbatch --array` over a small synthetic dataset, waits for the array and its dependent merge
# job, and checks that the merged file is byte-identical to one uninterrupted `unipose9d batch`
# run (merged alone, i.e. sorted by key).
#
# Usage: tests/slurm/run.sh BIN [WEIGHTS]   (BIN: the unipose9d binary)
# Exit: 0 passed, 77 skipped (Slurm or munge missing and not installable, not root, daemons that
# do not start; the reason is printed), anything else failed. With UNIPOSE9D_SLURM_INSTALL=1 the
# Debian packages slurm-wlm and munge are installed first when missing (root and apt-get needed).
set -euo pipefail

BIN=$(realpath "$1")
ROOT=$(cd "$(dirname "$0")/../.." && pwd)
WEIGHTS=$(realpath "${2:-$ROOT/weights/unipose9d.safetensors}")
SHARDS=3
skip() { echo "SKIP slurm test: $*"; exit 77; }
fail() { echo "FAIL slurm test: $*"; exit 1; }

[ "$(id -u)" = 0 ] || skip "needs root to start munged, slurmctld and slurmd"
if ! command -v sbatch >/dev/null || ! command -v slurmctld >/dev/null || ! command -v munged >/dev/null; then
    if [ "${UNIPOSE9D_SLURM_INSTALL:-0}" = 1 ] && command -v apt-get >/dev/null; then
        (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq slurm-wlm munge) \
            >/dev/null 2>&1 || skip "apt-get install slurm-wlm munge failed"
    else
        skip "slurm-wlm/munge not installed (set UNIPOSE9D_SLURM_INSTALL=1 to install them)"
    fi
fi

WORK=$(mktemp -d /tmp/unipose9d-slurm.XXXXXX)
PIDS=()
cleanup() {
    for p in "${PIDS[@]}"; do kill "$p" 2>/dev/null || true; done
    sleep 1
    for p in "${PIDS[@]}"; do kill -9 "$p" 2>/dev/null || true; done
    [ "${UNIPOSE9D_SLURM_KEEP:-0}" = 1 ] || rm -rf "$WORK"
}
trap cleanup EXIT
mkdir -p "$WORK"/{munge,state,spool,log,bin,submit}

# munge, private to this test (own key, socket and seed file).
dd if=/dev/urandom of="$WORK/munge/munge.key" bs=1024 count=1 status=none
chmod 400 "$WORK/munge/munge.key"
SOCK="$WORK/munge/munge.socket"
munged --force --key-file="$WORK/munge/munge.key" --socket="$SOCK" \
    --pid-file="$WORK/munge/munged.pid" --log-file="$WORK/log/munged.log" \
    --seed-file="$WORK/munge/munge.seed" >/dev/null 2>&1 || skip "munged does not start: $(cat "$WORK/log/munged.log" 2>/dev/null | tail -3)"
sleep 0.5
PIDS+=("$(cat "$WORK/munge/munged.pid")")

# Free ports for slurmctld and slurmd.
read -r CTLD_PORT SLURMD_PORT < <(python3 -c '
import socket
ss=[socket.socket() for _ in range(2)]
for s in ss: s.bind(("127.0.0.1", 0))
print(*[s.getsockname()[1] for s in ss])')
HOST=$(hostname -s)
CPUS=$(nproc)
MEM_MB=$(( $(awk '/MemTotal/ {print $2}' /proc/meminfo) / 1024 / 2 ))
export SLURM_CONF="$WORK/slurm.conf"
cat > "$SLURM_CONF" <<CONF
ClusterName=unipose9dtest
SlurmctldHost=$HOST(127.0.0.1)
SlurmctldPort=$CTLD_PORT
SlurmdPort=$SLURMD_PORT
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
AuthInfo=socket=$SOCK
CredType=cred/munge
StateSaveLocation=$WORK/state
SlurmdSpoolDir=$WORK/spool
SlurmctldPidFile=$WORK/slurmctld.pid
SlurmdPidFile=$WORK/slurmd.pid
SlurmctldLogFile=$WORK/log/slurmctld.log
SlurmdLogFile=$WORK/log/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
MpiDefault=none
SwitchType=switch/none
ReturnToService=2
SchedulerType=sched/backfill
SlurmctldTimeout=30
SlurmdTimeout=30
NodeName=$HOST NodeAddr=127.0.0.1 CPUs=$CPUS RealMemory=$MEM_MB State=UNKNOWN
PartitionName=test Nodes=$HOST Default=YES MaxTime=INFINITE State=UP
CONF

slurmctld -i -f "$SLURM_CONF" >/dev/null 2>&1 || skip "slurmctld does not start: $(tail -3 "$WORK/log/slurmctld.log" 2>/dev/null)"
sleep 1
[ -f "$WORK/slurmctld.pid" ] && PIDS+=("$(cat "$WORK/slurmctld.pid")")
slurmd -f "$SLURM_CONF" >/dev/null 2>&1 || skip "slurmd does not start: $(tail -3 "$WORK/log/slurmd.log" 2>/dev/null)"
sleep 1
[ -f "$WORK/slurmd.pid" ] && PIDS+=("$(cat "$WORK/slurmd.pid")")
for _ in $(seq 60); do
    state=$(sinfo -h -n "$HOST" -o %t 2>/dev/null || true)
    case "$state" in idle*|mix*|alloc*) break ;; esac
    sleep 1
done
case "$state" in idle*|mix*|alloc*) ;; *) skip "the node did not come up (state '$state'): $(tail -3 "$WORK/log/slurmd.log")" ;; esac

# A small synthetic dataset and the reference: one uninterrupted run, merged alone (sorted).
"$BIN" synth --out "$WORK/data" --scenes 3 --seed 3 --width 160 --height 120 --views 2 >/dev/null
ARGS="--preset fast --pairs 256 --no-timings --allow-failures"
# shellcheck disable=SC2086
"$BIN" batch --dataset "$WORK/data" --format bop --weights "$WEIGHTS" --seed 7 --quiet $ARGS \
    --out "$WORK/full.jsonl" 2>"$WORK/log/full.err" || fail "reference batch run: $(tail -3 "$WORK/log/full.err")"
"$BIN" merge "$WORK/reference.jsonl" "$WORK/full.jsonl" 2>/dev/null

# The array, as a user submits it (resources scaled down to this node).
ln -s "$BIN" "$WORK/bin/unipose9d"
cd "$WORK/submit"
# Slurm opens --output before the script runs: its logs/ folder must exist at submission.
mkdir -p logs
JOB=$(PATH="$WORK/bin:$PATH" DATASET="$WORK/data" FORMAT=bop WEIGHTS="$WEIGHTS" SEED=7 \
    OUTDIR="$WORK/out" BATCH_ARGS="$ARGS" \
    sbatch --parsable --array=0-$((SHARDS - 1)) --cpus-per-task=1 --mem=512M --time=00:20:00 \
    "$ROOT/docs/slurm_batch.sh") || fail "sbatch refused the script"
JOB=${JOB%%;*}
echo "submitted array job $JOB ($SHARDS tasks)"
for _ in $(seq 600); do
    [ -z "$(squeue -h 2>/dev/null)" ] && break
    sleep 1
done
[ -f "$WORK/out/results.jsonl" ] || {
    squeue 2>&1 | head; find "$WORK/submit" -name '*.out' -exec tail -5 {} \; ;
    fail "no merged results after 600 s"
}
n_shards=$(ls "$WORK"/out/shard_*.jsonl | wc -l)
[ "$n_shards" = "$SHARDS" ] || fail "$n_shards shard files, expected $SHARDS"
cmp "$WORK/out/results.jsonl" "$WORK/reference.jsonl" \
    || fail "merged shards differ from one uninterrupted run"
[ "$(sort "$WORK/full.jsonl")" = "$(sort "$WORK/out/results.jsonl")" ] \
    || fail "merged lines are not the lines of one run"
echo "PASS slurm test: $SHARDS shards + merge byte-identical to one run ($(wc -l < "$WORK/reference.jsonl") records)"
