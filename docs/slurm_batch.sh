#!/bin/bash
# Slurm job array running `unipose9d batch` in N shards, then one dependent job merging them.
# Submit with:   sbatch --array=0-7 docs/slurm_batch.sh
# Each array task picks its shard from SLURM_ARRAY_TASK_ID / SLURM_ARRAY_TASK_MIN /
# SLURM_ARRAY_TASK_COUNT (docs/BATCH.md); a requeued or resubmitted task resumes its own file.
#SBATCH --job-name=unipose9d-batch
#SBATCH --cpus-per-task=8
#SBATCH --mem=8G
#SBATCH --time=04:00:00
#SBATCH --requeue
#SBATCH --output=logs/%x-%A_%a.out
set -euo pipefail

DATASET=${DATASET:-/data/real275/real_test}
FORMAT=${FORMAT:-nocs}
WEIGHTS=${WEIGHTS:-/models/unipose9d.safetensors}
OUTDIR=${OUTDIR:-results/${SLURM_ARRAY_JOB_ID}}
SEED=${SEED:-0}
# BATCH_ARGS: further `unipose9d batch` options, e.g. "--preset fast --no-timings".
mkdir -p "$OUTDIR" logs

unipose9d batch --dataset "$DATASET" --format "$FORMAT" --weights "$WEIGHTS" \
    --seed "$SEED" --threads "${SLURM_CPUS_PER_TASK:-8}" --quiet ${BATCH_ARGS:-} \
    --out "$OUTDIR/shard_${SLURM_ARRAY_TASK_ID}.jsonl"

# The last task to finish is not known in advance: the first task submits the merge job, which
# starts once every task of the array has finished successfully.
if [ "${SLURM_ARRAY_TASK_ID}" = "${SLURM_ARRAY_TASK_MIN:-0}" ]; then
    sbatch --dependency="afterok:${SLURM_ARRAY_JOB_ID}" --job-name=unipose9d-merge \
        --output="logs/%x-%j.out" \
        --wrap="unipose9d merge '$OUTDIR/results.jsonl' '$OUTDIR'/shard_*.jsonl"
fi
