#!/usr/bin/env bash
# Submits a dataset's array job and its merge, which waits for every task
# of the array to succeed (afterok). Prints the two job ids.
#
#   RECIPE=datasets/paper.toml OUT=/data/paper/dataset tools/slurm/submit.sh
#   RECIPE=datasets/quickstart.toml OUT=output/quickstart/dataset tools/slurm/submit.sh --array=0-3 --cpus-per-task=1
#
# Arguments go to the array's sbatch (they override the script's #SBATCH
# lines). The jobs inherit this environment (GEN, RECIPE, OUT); their logs go
# to LOGS (default: the current folder).
set -euo pipefail
LOGS=$(realpath "${LOGS:-.}")
cd "$(dirname "$0")/../.."
array=$(sbatch --parsable --output="$LOGS/%x-%A_%a.out" "$@" tools/slurm/gen-dataset.sbatch)
merge=$(sbatch --parsable --output="$LOGS/%x-%j.out" --dependency="afterok:${array%%;*}" \
    tools/slurm/merge.sbatch)
echo "$array $merge"
