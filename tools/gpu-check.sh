#!/usr/bin/env bash
# On a machine with a GPU: a few training steps of every model and one
# oracle shard on burn's GPU backend (wgpu) beside the CPU backend, with
# each one's throughput. Needs tools built with the `gpu`
# feature:
#
#   cargo build --release --features gpu --bins       # here
#   BIN=target/release tools/gpu-check.sh              # there
#
# (Where the binaries travel to a machine without a registry: strip them,
# carry them, and bring the Vulkan loader if `ldconfig -p | grep libvulkan`
# finds none.) The dataset is the quickstart recipe's, generated here in
# WORK (default /tmp/gpu-check); every stage is timed on the CPU first,
# then on the GPU, with the quickstart presets cut to one epoch.
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${BIN:-target/release}
WORK=${WORK:-/tmp/gpu-check}
export XDG_RUNTIME_DIR=${XDG_RUNTIME_DIR:-/tmp}
mkdir -p "$WORK"
echo "== machine: $(nproc) cores; $(nvidia-smi --query-gpu=name,memory.total --format=csv,noheader 2>/dev/null || echo 'no nvidia-smi')"
"$BIN/gen-dataset" --recipe datasets/quickstart.toml --out "$WORK/dataset" > "$WORK/gen.log" 2>&1
# One-epoch copies of the quickstart presets.
one_epoch() { sed -e 's/^epochs = .*/epochs = 1/' "assets/configs/$1" > "$WORK/$1"; }
for c in touch_quickstart.toml recon_quickstart.toml ae_quickstart.toml; do one_epoch "$c"; done
timed() { # timed LABEL COMMAND...: its wall seconds and the lines it prints about speed
    local label=$1; shift
    local start; start=$(date +%s.%N)
    "$@" > "$WORK/last.log" 2>&1 || { echo "  $label: FAILED"; tail -5 "$WORK/last.log"; return 1; }
    local end; end=$(date +%s.%N)
    printf '  %-32s %7.1f s  %s\n' "$label" "$(echo "$end - $start" | bc)" \
        "$(grep -Eo '[0-9.]+ (examples|objects)/s' "$WORK/last.log" | tail -1)"
}
for device in cpu wgpu; do
    echo "== $device"
    D="$WORK/$device"
    rm -rf "$D" && mkdir -p "$D"
    cp -r "$WORK/dataset" "$D/dataset"
    timed "train-touch (1 epoch)" "$BIN/train-touch" --config "$WORK/touch_quickstart.toml" \
        --dataset "$D/dataset" --out "$D/touch" --device "$device"
    timed "gen-dataset touch-charts" "$BIN/gen-dataset" touch-charts "$D/dataset" \
        --touch-model "$D/touch" --device "$device"
    for s in t_g vt_g; do
        timed "train-recon $s (1 epoch)" "$BIN/train-recon" --config "$WORK/recon_quickstart.toml" \
            --setting "$s" --dataset "$D/dataset" --out "$D/recon_$s" --device "$device"
        timed "gen-dataset oracle $s (1 shard)" "$BIN/gen-dataset" oracle "$D/dataset" \
            --recon "$D/recon_$s" --splits test --shard-index 0 --num-shards 4 --device "$device"
    done
    timed "train-ae t_g (1 epoch)" "$BIN/train-ae" --config "$WORK/ae_quickstart.toml" \
        --recon "$D/recon_t_g" --dataset "$D/dataset" --out "$D/ae_t_g" --device "$device"
    timed "train-policy random t_g" "$BIN/train-policy" --policy random --recon "$D/recon_t_g" \
        --dataset "$D/dataset" --out "$D/policy_random" --device "$device"
done
