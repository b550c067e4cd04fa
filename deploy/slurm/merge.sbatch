#!/bin/bash
# Joins the shards of a `campaign.sbatch` array (CAMPAIGN_JOB = its job id) into the runs.csv
# and summary.md of one unsharded run: `hil campaign merge` refuses missing, duplicate or
# foreign shards and names them.
#SBATCH --job-name=hil-campaign-merge
#SBATCH --cpus-per-task=1
#SBATCH --mem=8G
#SBATCH --time=00:10:00
#SBATCH --output=slurm-%j-merge.out
set -euo pipefail

HIL=${HIL:-target/release/hil}
OUT=${OUT:-runs/campaign-${CAMPAIGN_JOB:?set CAMPAIGN_JOB to the array job id}}

exec "$HIL" campaign merge "${OUT}"/shard-* --out "${OUT}/merged"
