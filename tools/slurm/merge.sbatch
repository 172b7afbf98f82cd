#!/bin/bash
# After every worker of gen-dataset.sbatch: the manifest, then a check of
# every shard against it.
#SBATCH --job-name=gen-dataset-merge
#SBATCH --time=01:00:00
set -euo pipefail
GEN=${GEN:-gen-dataset}
OUT=${OUT:-output/paper/dataset}
"$GEN" manifest "$OUT"
"$GEN" verify "$OUT"
