#!/usr/bin/env bash
# Trains the PyTorch twin of the reconstruction model (T_G) from a
# dataset's shards and tests it as `train-recon` does: the
# check that the paper's architecture learns here as the authors' PyTorch
# code would.
#
#   tools/twin-recon.sh DATASET OUT.json [recon_torch_train.py options]
#   tools/twin-recon.sh output/mid/dataset output/twin/paper_graph.json
#   tools/twin-recon.sh output/mid/dataset output/twin/locality.json --locality
#
# DATASET needs the touch-charts stage. The defaults are
# assets/configs/recon_mid.toml's (20 epochs, batch 4, Adam 1e-3, the ln-CD
# loss, sphere 0.16 m, 1000 points a side, 3000 in the test) with the
# paper's graph; compare with `train-recon --config recon_mid.toml` with
# `touch_locality_m = 0` (or, with --locality, as it is). The graph comes
# from the Rust bench (ACTIVETOUCH_BENCH_TWIN). PyTorch, mcap and numpy are
# installed into TORCH_VENV (default /tmp/torch) if missing: PyPI's torch
# wheel, about 3 GB with its CUDA libraries.
set -euo pipefail
cd "$(dirname "$0")/.."
if [ $# -lt 2 ]; then
    echo "usage: tools/twin-recon.sh DATASET OUT.json [options]" >&2
    exit 2
fi
DATASET=$1 OUT=$2
shift 2
VENV=${TORCH_VENV:-/tmp/torch}
if ! "$VENV/bin/python" -c "import torch, mcap, mcap_protobuf, numpy" 2>/dev/null; then
    echo "== installing PyTorch, mcap and numpy into $VENV"
    python3 -m venv "$VENV"
    "$VENV/bin/pip" install --quiet torch numpy mcap mcap-protobuf-support
fi
GRAPH=$(mktemp -d)
trap 'rm -rf "$GRAPH"' EXIT
echo "== the graph (cargo bench, release)"
ACTIVETOUCH_BENCH_TWIN="$GRAPH" ACTIVETOUCH_BENCH_SETTINGS=t_g \
    cargo bench --workspace --bench recon > /dev/null
mkdir -p "$(dirname "$OUT")"
echo "== training the twin"
"$VENV/bin/python" tests/python/recon_torch_train.py "$DATASET" "$GRAPH/graph_t_g.json" "$OUT" "$@"
