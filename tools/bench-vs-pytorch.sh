#!/usr/bin/env bash
# The training step of each model in burn and in its PyTorch twin, timed in
# one run on the same cores:
#
#   tools/bench-vs-pytorch.sh            # 2 threads on each side
#   THREADS=1 tools/bench-vs-pytorch.sh
#   ROUNDS=3 STEPS=9 tools/bench-vs-pytorch.sh
#
# - the touch CNN (Table 5), batch 32, forward + backward + Adam:
#   lib/touch-cnn/benches/touch_cnn.rs against tests/python/touch_cnn_torch.py;
# - the reconstruction model of the mid presets
#   (assets/configs/recon_mid_{t_g,vt_g}.toml: their GCN, batch, touch
#   locality and planes) in T_G and V&T_G, forward + backward + Adam:
#   lib/recon/benches/recon.rs (ACTIVETOUCH_BENCH_TWIN) against
#   tests/python/recon_torch.py, which reads the graph the Rust bench writes;
#   burn's steps alternate between the fused host operations (the default:
#   graph aggregation, positional code, batch norm + ReLU) and the tensor
#   operations they replace (ACTIVETOUCH_BENCH_UNFUSED=1).
#
# A machine whose speed drifts (a shared VM) disturbs one side more than
# the other, so the sides take turns: ROUNDS rounds (default 2) of burn
# then PyTorch, each the median of STEPS steps (default 7); a side's figure
# is its fastest round. One line per model ends in `ratio R` (burn's time /
# PyTorch's; below 1: burn is faster). PyTorch (CPU) is installed into
# TORCH_VENV (default /tmp/torch) if missing: PyPI's wheel, about 3 GB with
# its CUDA libraries.
set -euo pipefail
cd "$(dirname "$0")/.."
THREADS=${THREADS:-2}
ROUNDS=${ROUNDS:-2}
VENV=${TORCH_VENV:-/tmp/torch}
if ! "$VENV/bin/python" -c "import torch" 2>/dev/null; then
    echo "== installing PyTorch into $VENV"
    python3 -m venv "$VENV"
    "$VENV/bin/pip" install --quiet torch numpy
fi
export RAYON_NUM_THREADS=$THREADS ACTIVETOUCH_BENCH_STEPS=${STEPS:-7}
TWIN=$(mktemp -d)
trap 'rm -rf "$TWIN"' EXIT
echo "== building the benches"
cargo bench --workspace --bench touch_cnn --bench recon --no-run 2>/dev/null
# Every round's lines, tagged: `touch burn S`, `touch pytorch S`,
# `t_g burn S`, `t_g unfused S`, `t_g pytorch S`, …
LINES="$TWIN/lines"
for round in $(seq "$ROUNDS"); do
    echo "== round $round of $ROUNDS: burn"
    ACTIVETOUCH_BENCH_ONLY=ours cargo bench --workspace --bench touch_cnn 2>/dev/null | tee >(cat >&2) |
        sed -n 's/.*our layers *\([0-9.]*\) s per training step.*/touch burn \1/p' >>"$LINES"
    ACTIVETOUCH_BENCH_UNFUSED=1 ACTIVETOUCH_BENCH_TWIN="$TWIN" cargo bench --workspace --bench recon 2>/dev/null |
        tee >(cat >&2) | sed -n 's/^ *\([a-z_]*\) *\(burn\|unfused\) \([0-9.]*\) s per step.*/\1 \2 \3/p' >>"$LINES"
    echo "== round $round of $ROUNDS: PyTorch"
    "$VENV/bin/python" tests/python/touch_cnn_torch.py "$THREADS" | tee >(cat >&2) |
        sed -n 's/.*: \([0-9.]*\) s per training step.*/touch pytorch \1/p' >>"$LINES"
    "$VENV/bin/python" tests/python/recon_torch.py "$TWIN" "$THREADS" | tee >(cat >&2) |
        sed -n 's/^ *\([a-z_]*\) *pytorch \([0-9.]*\) s per step.*/\1 pytorch \2/p' >>"$LINES"
done
best() { # best MODEL SIDE: the fastest round's seconds
    awk -v m="$1" -v s="$2" '$1 == m && $2 == s { if (b == "" || $3 < b) b = $3 } END { print b }' "$LINES"
}
ratio() { python3 -c "print(f'{$1 / $2:.2f}')"; }
echo
echo "== $(nproc) cores here, $THREADS threads each side, fastest of $ROUNDS rounds; $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs)"
b=$(best touch burn) t=$(best touch pytorch)
echo "touch CNN (Table 5), batch 32: burn ${b} s, PyTorch ${t} s per training step, ratio $(ratio "$b" "$t")"
for s in t_g vt_g; do
    b=$(best "$s" burn) u=$(best "$s" unfused) t=$(best "$s" pytorch)
    echo "reconstruction $s (mid preset): burn ${b} s, PyTorch ${t} s per training step, ratio $(ratio "$b" "$t") (unfused: ${u} s, ratio $(ratio "$u" "$t"))"
done
