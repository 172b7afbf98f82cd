#!/usr/bin/env bash
# The training step of each model in burn and in its PyTorch twin, timed in
# one run on the same cores:
#
#   tools/bench-vs-pytorch.sh            # 2 threads on each side
#   THREADS=1 tools/bench-vs-pytorch.sh
#
# - the touch CNN (Table 5), batch 32, forward + backward + Adam:
#   lib/touch-cnn/benches/touch_cnn.rs against tests/python/touch_cnn_torch.py;
# - the reconstruction model of the mid presets
#   (assets/configs/recon_mid_{t_g,vt_g}.toml: their GCN, batch, touch
#   locality and planes) in T_G and V&T_G, forward + backward + Adam:
#   lib/recon/benches/recon.rs (ACTIVETOUCH_BENCH_TWIN) against
#   tests/python/recon_torch.py, which reads the graph the Rust bench writes;
#   burn's side twice, with the graph aggregation fused (the default) and
#   as tensor operations (ACTIVETOUCH_TENSOR_AGGREGATION=1, the path before
#   the fused one).
#
# One line per model ends in `ratio R` (burn's time / PyTorch's; below 1:
# burn is faster). PyTorch (CPU) is installed into TORCH_VENV (default
# /tmp/torch) if missing: PyPI's wheel, about 3 GB with its CUDA libraries.
set -euo pipefail
cd "$(dirname "$0")/.."
THREADS=${THREADS:-2}
VENV=${TORCH_VENV:-/tmp/torch}
if ! "$VENV/bin/python" -c "import torch" 2>/dev/null; then
    echo "== installing PyTorch into $VENV"
    python3 -m venv "$VENV"
    "$VENV/bin/pip" install --quiet torch numpy
fi
export RAYON_NUM_THREADS=$THREADS
TWIN=$(mktemp -d)
trap 'rm -rf "$TWIN"' EXIT
echo "== burn (cargo bench, release)"
touch_burn=$(ACTIVETOUCH_BENCH_ONLY=ours cargo bench --workspace --bench touch_cnn 2>/dev/null | tee >(cat >&2) |
    sed -n 's/.*our convolution *\([0-9.]*\) s per training step.*/\1/p')
recon_burn=$(ACTIVETOUCH_BENCH_TWIN="$TWIN" cargo bench --workspace --bench recon 2>/dev/null | tee >(cat >&2))
recon_tensor=$(ACTIVETOUCH_TENSOR_AGGREGATION=1 ACTIVETOUCH_BENCH_TWIN="$TWIN" cargo bench --workspace --bench recon 2>/dev/null | tee >(cat >&2))
echo "== PyTorch"
touch_torch=$("$VENV/bin/python" tests/python/touch_cnn_torch.py "$THREADS" | tee >(cat >&2) |
    sed -n 's/.*: \([0-9.]*\) s per training step.*/\1/p')
recon_torch=$("$VENV/bin/python" tests/python/recon_torch.py "$TWIN" "$THREADS" | tee >(cat >&2))
ratio() { python3 -c "print(f'{$1 / $2:.2f}')"; }
step() { # step OUTPUT SETTING SIDE: seconds per step of SETTING
    echo "$1" | sed -n "s/^ *$2 *$3 \([0-9.]*\) s per step.*/\1/p"
}
echo
echo "== $(nproc) cores here, $THREADS threads each side; $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs)"
echo "touch CNN (Table 5), batch 32: burn ${touch_burn} s, PyTorch ${touch_torch} s per training step, ratio $(ratio "$touch_burn" "$touch_torch")"
for s in t_g vt_g; do
    b=$(step "$recon_burn" "$s" burn)
    u=$(step "$recon_tensor" "$s" burn)
    t=$(step "$recon_torch" "$s" pytorch)
    echo "reconstruction $s (mid preset): burn ${b} s, PyTorch ${t} s per training step, ratio $(ratio "$b" "$t") (tensor aggregation: ${u} s, ratio $(ratio "$u" "$t"))"
done
