#!/bin/bash
# Slurm job array running `unipose9d batch` in N shards, then one dependent job merging them.
#
# Submit (from the folder where logs/ and results/ should go):
#   bash docs/slurm_batch.sh 0-7            # creates logs/, then runs: sbatch --array=0-7 <this script>
#   mkdir -p logs && sbatch --array=0-7 docs/slurm_batch.sh   # the same by hand
# Slurm opens --output=logs/... before the script runs, so logs/ must exist at submission: the
# first form creates it; with plain sbatch, create it first.
#
# Environment (all optional; exported to the job by sbatch):
#   DATASET  dataset folder                        (default /data/real275/real_test)
#   FORMAT   bop | nocs                            (default nocs)
#   WEIGHTS  weights file, passed as --weights     (default: unset = the model compiled into
#            the binary; before it was /models/unipose9d.safetensors)
#   OUTDIR   output folder                         (default results/<dataset folder name>; it no
#            longer contains the array job id, so a resubmission writes into the same folder)
#   SEED     base seed                             (default 0)
#
# Each array task picks its shard from SLURM_ARRAY_TASK_ID / SLURM_ARRAY_TASK_MIN /
# SLURM_ARRAY_TASK_COUNT (docs/BATCH.md) and writes $OUTDIR/shard_<task id>.jsonl. A requeued task
# (--requeue) or a resubmission with the same --array range and OUTDIR resumes its own file
# (objects already there are skipped). Resubmitting only some tasks (e.g. --array=3,5) works too:
# the merge job then merges every shard file in $OUTDIR.
#SBATCH --job-name=unipose9d-batch
#SBATCH --cpus-per-task=8
#SBATCH --mem=8G
#SBATCH --time=04:00:00
#SBATCH --requeue
#SBATCH --output=logs/%x-%A_%a.out
set -euo pipefail

if [ -z "${SLURM_JOB_ID:-}" ]; then
    # Not inside Slurm: submit this script as an array (logs/ first, Slurm needs it).
    mkdir -p logs
    exec sbatch --array="${1:-0-7}" "$0"
fi

DATASET=${DATASET:-/data/real275/real_test}
FORMAT=${FORMAT:-nocs}
OUTDIR=${OUTDIR:-results/$(basename "$DATASET")}
SEED=${SEED:-0}
# BATCH_ARGS: further `unipose9d batch` options, e.g. "--preset fast --no-timings".
WEIGHTS_ARGS=()
if [ -n "${WEIGHTS:-}" ]; then
    WEIGHTS_ARGS=(--weights "$WEIGHTS")
fi
mkdir -p "$OUTDIR" logs

unipose9d batch --dataset "$DATASET" --format "$FORMAT" "${WEIGHTS_ARGS[@]}" \
    --seed "$SEED" --threads "${SLURM_CPUS_PER_TASK:-8}" --quiet ${BATCH_ARGS:-} \
    --out "$OUTDIR/shard_${SLURM_ARRAY_TASK_ID}.jsonl"

# The last task to finish is not known in advance: the first task submits the merge job, which
# starts once every task of the array has finished successfully.
if [ "${SLURM_ARRAY_TASK_ID}" = "${SLURM_ARRAY_TASK_MIN:-0}" ]; then
    sbatch --dependency="afterok:${SLURM_ARRAY_JOB_ID}" --job-name=unipose9d-merge \
        --output="logs/%x-%j.out" \
        --wrap="unipose9d merge '$OUTDIR/results.jsonl' '$OUTDIR'/shard_*.jsonl"
fi
