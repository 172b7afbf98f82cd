"""The memorisation curves of assets/results/mid/ablations.md: the validation CD
on the 20 training objects against Adam steps, one run folder per lever:

    python assets/results/mid/memorisation_levers.py RUNS_DIR OUT.png

RUNS_DIR holds the runs named below (train-recon --out RUNS_DIR/NAME). Needs
matplotlib."""
import json, sys
import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt
runs = [("A_base", "the mid preset (burn init, per-epoch sampling, constant 1e-3)", None)]
names = {
    "B_sphere": "+ start at the sphere",
    "C_fresh": "+ fresh sampling every step",
    "D_sched": "+ warm-up 150 steps, peak 3e-3, cosine decay",
    "F_edges": "+ output layer without the dense touch edges",
    "G_planes": "+ touch planes (normal, signed distance)",
    "FG_combo": "+ both: output layer without touch edges, touch planes (stopped at 450 steps)",
}
fig, ax = plt.subplots(figsize=(9, 5.5), dpi=110)
old = {5: 4.15e-3, 100: 1.11e-3, 250: 8.49e-4, 500: 7.26e-4, 1000: 5.62e-4, 1140: 4.93e-4, 1500: 4.77e-4, 2000: 4.40e-4, 2500: 3.88e-4, 3000: 3.71e-4}
ax.plot(list(old), list(old.values()), "k--o", ms=3, label="the mid preset as committed (table above)")
for n, label in names.items():
    try:
        rows = [json.loads(l) for l in open(f"{sys.argv[1]}/{n}/metrics.jsonl")]
    except FileNotFoundError:
        continue
    ax.plot([5 * (r["epoch"] + 1) for r in rows], [r["validation_loss"] for r in rows], lw=1, label=label)
ax.axhline(1.322e-4, color="grey", lw=1, ls=":", label="sampling floor: the truth against itself, 1000 points a side")
ax.axhline(1.0e-4, color="red", lw=1, ls=":", label="the goal, 1.0e-4")
ax.set_yscale("log"); ax.set_ylim(8e-5, 6e-3); ax.set_xlim(0, 3000)
ax.set_xlabel("Adam steps (batch 4; 20 training objects, 5 fixed grasps each)")
ax.set_ylabel("CD on the training objects (m², 1000 points a side)")
ax.set_title("Memorisation test, T_G, 4 x 64 GCN with the touch locality")
ax.grid(True, which="both", alpha=0.3); ax.legend(fontsize=8)
fig.tight_layout(); fig.savefig(sys.argv[2])
