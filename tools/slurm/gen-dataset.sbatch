#!/bin/bash
# A dataset as a Slurm array job: one worker per array task, each making
# the shards i with i mod N = I (no coordinator), then merge.sbatch once
# they all succeeded. Submit both with tools/slurm/submit.sh.
#SBATCH --job-name=gen-dataset
#SBATCH --array=0-63
#SBATCH --cpus-per-task=4
#SBATCH --time=12:00:00
set -euo pipefail
GEN=${GEN:-gen-dataset}                  # the tool (copy target/release/gen-dataset to the nodes)
RECIPE=${RECIPE:-datasets/paper.toml}
OUT=${OUT:-output/paper/dataset}         # a folder every node sees
"$GEN" --recipe "$RECIPE" --out "$OUT" \
    --shard-index "$SLURM_ARRAY_TASK_ID" --num-shards "$SLURM_ARRAY_TASK_COUNT" \
    --threads "${SLURM_CPUS_PER_TASK:-1}"
