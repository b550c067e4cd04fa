#!/bin/bash
# A campaign as a Slurm job array: array task I runs shard I/N of the grid (`hil campaign
# --shard`, 0-based like SLURM_ARRAY_TASK_ID), N = the array's size. Every shard writes its
# own directory; `merge.sbatch` joins them once all succeeded (docs/campaign.md):
#
#   jid=$(sbatch --parsable deploy/slurm/campaign.sbatch)
#   sbatch --dependency=afterok:$jid --export=ALL,CAMPAIGN_JOB=$jid deploy/slurm/merge.sbatch
#
# Run from the repository's root on a shared file system (the spec, its scenario, plant and
# bank files, and the output directory must be visible from every node), with `hil` built
# (`cargo build --release -p hil`) or on PATH (set HIL).
#SBATCH --job-name=hil-campaign
#SBATCH --array=0-15
#SBATCH --cpus-per-task=4
#SBATCH --mem-per-cpu=256M
#SBATCH --time=00:30:00
#SBATCH --output=slurm-%A_%a.out
set -euo pipefail

SPEC=${SPEC:-config/campaigns/paper-grid.toml}
HIL=${HIL:-target/release/hil}
OUT=${OUT:-runs/campaign-${SLURM_ARRAY_JOB_ID}}
# The shard count: the array's size (--array=0-15%4 still has 16 tasks), or SHARDS when one
# failed task is rerun alone (--array=7 is an array of one).
N=${SHARDS:-${SLURM_ARRAY_TASK_COUNT:-$((SLURM_ARRAY_TASK_MAX + 1))}}

exec "$HIL" campaign "$SPEC" \
    --shard "${SLURM_ARRAY_TASK_ID}/${N}" \
    --threads "${SLURM_CPUS_PER_TASK:-1}" \
    --out "${OUT}/shard-${SLURM_ARRAY_TASK_ID}"
