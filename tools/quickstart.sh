#!/usr/bin/env bash
# The whole pipeline on one recipe, every stage and trainer, then the
# evaluation report:
#
#   tools/quickstart.sh                 # datasets/quickstart.toml → output/quickstart/ (5–6 min on 2 cores)
#   PRESET=mid tools/quickstart.sh      # datasets/mid.toml → output/mid/ (about 2 h on 2 cores)
#   PRESET=paper tools/quickstart.sh    # datasets/paper.toml → output/paper/ (the paper's scale: a GPU
#                                       # and days; on a cluster run each stage as its own job)
#
# Everything lands in one folder, output/PRESET/: the dataset in dataset/
# and every run folder beside it, the report in report/.
#
# Environment (all optional): PRESET (quickstart, mid or paper: the recipe,
# the output folder and the *_PRESET.toml configs below default to it),
# RECIPE (the dataset recipe), OUT (the output folder), CONFIGS (a folder
# with touch/recon/ae/ddqn/ddqn_m/supervised *_PRESET.toml presets), BIN (a
# folder of built tools; default: build them with cargo --release),
# FULL_SETTINGS (settings that get every policy; the others get the
# untrained baselines; default t_g, paper: all four), BLIND_SETTINGS
# (settings whose touch-blind baseline model is trained; default: all for
# the quickstart, none for mid and paper), SEEDS (seeds of the random and
# even baselines; default 0 1 2, paper: 0 1 2 3 4). A setting's
# reconstruction config is recon_PRESET_SETTING.toml where there is one,
# else recon_PRESET.toml.
#
# Resumable: a stage whose output is already there is skipped and an
# interrupted trainer continues from its checkpoint (--resume), so a
# rerun continues where the last one stopped.
set -euo pipefail
cd "$(dirname "$0")/.."
PRESET=${PRESET:-quickstart}
case "$PRESET" in
    quickstart | mid | paper) ;;
    *) echo "quickstart.sh: PRESET must be quickstart, mid or paper, not '$PRESET'" >&2; exit 2 ;;
esac
RECIPE=${RECIPE:-datasets/$PRESET.toml}
OUT=${OUT:-output/$PRESET}
CONFIGS=${CONFIGS:-assets/configs}
case "$PRESET" in
    quickstart) BLIND_SETTINGS=${BLIND_SETTINGS-t_p t_g vt_p vt_g} ;;
    *) BLIND_SETTINGS=${BLIND_SETTINGS-} ;;
esac
case "$PRESET" in
    paper) FULL_SETTINGS=${FULL_SETTINGS:-t_p t_g vt_p vt_g} SEEDS=${SEEDS:-0 1 2 3 4} ;;
    *) FULL_SETTINGS=${FULL_SETTINGS:-t_g} SEEDS=${SEEDS:-0 1 2} ;;
esac
SETTINGS="t_p t_g vt_p vt_g"
# (wgpu, which the generator tries for rendering, wants a runtime dir.)
export XDG_RUNTIME_DIR=${XDG_RUNTIME_DIR:-/tmp}
if [ -z "${BIN:-}" ]; then
    echo "== building the tools (cargo build --release)"
    cargo build --release --bins
    BIN=target/release
fi
DATA="$OUT/dataset"
START=$(date +%s)
step() { echo; echo "== [$(( $(date +%s) - START )) s] $*"; }
# Wall-clock seconds per phase, appended to $OUT/stage_times.tsv (a rerun
# appends its own lines; `evaluate` sums them per phase for the report).
PHASE="" PHASE_START=$START
phase() {
    local now; now=$(date +%s)
    if [ -n "$PHASE" ]; then printf '%s\t%s\n' "$PHASE" $(( now - PHASE_START )) >> "$OUT/stage_times.tsv"; fi
    PHASE="$1" PHASE_START=$now
}
done_run() { [ -f "$1/report.json" ]; }
# A run folder without a report was interrupted: continue it.
resume() { if [ -d "$1" ]; then echo --resume; fi; }
mkdir -p "$OUT"

phase "gen-dataset (objects, vision, grasps)"
step "gen-dataset: objects, ground truth, vision images, grasp/touch tables ($RECIPE)"
"$BIN/gen-dataset" --recipe "$RECIPE" --out "$DATA"

phase "train-touch"
step "train-touch: the touch CNN"
done_run "$OUT/touch" || "$BIN/train-touch" --config "$CONFIGS/touch_${PRESET}.toml" \
    --dataset "$DATA" --out "$OUT/touch" $(resume "$OUT/touch")

phase "gen-dataset touch-charts"
step "gen-dataset touch-charts: the touch CNN's chart of every touch"
"$BIN/gen-dataset" touch-charts "$DATA" --touch-model "$OUT/touch"

recon_config() { # recon_config SETTING
    if [ -f "$CONFIGS/recon_${PRESET}_$1.toml" ]; then echo "$CONFIGS/recon_${PRESET}_$1.toml"
    else echo "$CONFIGS/recon_${PRESET}.toml"; fi
}
for s in $SETTINGS; do
    phase "train-recon $s"
    step "train-recon $s: the chart-based reconstruction model"
    done_run "$OUT/recon_$s" || "$BIN/train-recon" --config "$(recon_config "$s")" \
        --setting "$s" --dataset "$DATA" --out "$OUT/recon_$s" $(resume "$OUT/recon_$s")
    case " $BLIND_SETTINGS " in *" $s "*) ;; *) continue ;; esac
    phase "train-recon $s --touch-blind"
    step "train-recon $s --touch-blind: the same model blind to touches (the baseline)"
    done_run "$OUT/recon_blind_$s" || "$BIN/train-recon" --config "$(recon_config "$s")" \
        --setting "$s" --dataset "$DATA" --out "$OUT/recon_blind_$s" --touch-blind \
        $(resume "$OUT/recon_blind_$s")
done

for s in $SETTINGS; do
    # Every setting's test split (Table 2); the policy-train split too
    # where the learned policies train (NN reads its greedy sequences).
    splits=test
    case " $FULL_SETTINGS " in *" $s "*) splits=test,policy_train ;; esac
    phase "gen-dataset oracle $s"
    step "gen-dataset oracle $s: greedy-oracle tables ($splits)"
    "$BIN/gen-dataset" oracle "$DATA" --recon "$OUT/recon_$s" --splits "$splits"
done

for s in $FULL_SETTINGS; do
    phase "train-ae $s"
    step "train-ae $s: the autoencoder of predicted shapes"
    done_run "$OUT/ae_$s" || "$BIN/train-ae" --config "$CONFIGS/ae_${PRESET}.toml" \
        --recon "$OUT/recon_$s" --dataset "$DATA" --out "$OUT/ae_$s" $(resume "$OUT/ae_$s")
done

policy() { # policy SETTING NAME SEED [extra train-policy arguments]
    local s=$1 p=$2 seed=$3; shift 3
    local out="$OUT/policy_${p}_${s}_seed${seed}"
    step "train-policy $p ($s, seed $seed)"
    done_run "$out" || "$BIN/train-policy" --policy "$p" --recon "$OUT/recon_$s" \
        --dataset "$DATA" --out "$out" --seed "$seed" $(resume "$out") "$@"
}
# Two runs at once where each keeps about one core busy (the baselines'
# short runs, the two DDQN trainers): `lane` starts one in the background,
# its lines prefixed with its name; `lanes_done` waits for them and fails
# if one failed.
LANES=()
lane() { # lane SETTING NAME SEED [extra train-policy arguments]
    local tag="[$2 $1 seed $3]"
    ( policy "$@" 2>&1 | sed -u "s/^/$tag /" ) &
    LANES+=("$!")
}
lanes_done() {
    local failed=0
    for pid in "${LANES[@]}"; do wait "$pid" || failed=1; done
    LANES=()
    if [ "$failed" != 0 ]; then echo "quickstart: a policy run failed (its lines above)"; exit 1; fi
}
for s in $SETTINGS; do
    phase "train-policy $s: baselines and oracle"
    for seed in $SEEDS; do
        lane "$s" random "$seed"
        lane "$s" even "$seed"
        lanes_done
    done
    policy "$s" oracle 0
done
for s in $FULL_SETTINGS; do
    phase "train-policy $s: learned policies"
    policy "$s" mfba 0
    policy "$s" leba 0
    policy "$s" nn 0 --ae "$OUT/ae_$s"
    policy "$s" supervised 0 --ae "$OUT/ae_$s" --config "$CONFIGS/supervised_${PRESET}.toml"
    lane "$s" ddqn_l 0 --ae "$OUT/ae_$s" --config "$CONFIGS/ddqn_${PRESET}.toml"
    lane "$s" ddqn_m 0 --config "$CONFIGS/ddqn_m_${PRESET}.toml"
    lanes_done
done

step "evaluate: the paper's tables and figures"
phase "evaluate"
report=$("$BIN/evaluate" --run "$OUT")
phase ""
# (The report lists every phase but its own, which is short.)
step "done: the report is $report"
