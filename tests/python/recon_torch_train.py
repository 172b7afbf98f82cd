"""Trains the PyTorch twin of the reconstruction model (recon_torch.py) from
an activetouch dataset's shards, as `train-recon` does, and tests it as
`train-recon`'s test evaluation does: the check that the paper's
architecture learns here as the authors' PyTorch code would (issue 40).

    python recon_torch_train.py DATASET GRAPH_JSON OUT.json [options]

DATASET: a dataset folder with the `touch_charts` stage (`gen-dataset
touch-charts`). GRAPH_JSON: the graph the Rust bench writes
(`ACTIVETOUCH_BENCH_TWIN=DIR cargo bench --bench recon` →
DIR/graph_t_g.json), with its initial sphere of 0.25 m scaled to
--sphere-radius. Only T_G (all four fingers per grasp).

What it shares with `train-recon` (assets/configs/recon_mid.toml): the
shards, the splits, the slot contents (a touch's chart; the flat template
at the sensor pose for a finger that touched nothing; nothing else), the
graph, the loss (ln of the Chamfer distance between `mesh-points` points
drawn by area on the predicted surface and `truth-points` ground-truth
points, mean over the batch), Adam at the learning rate, the batch size,
the epochs and the instances (every training object once per epoch with a
uniform 0..5 random actions), the best epoch by the validation CD, and the
test evaluation (CD after 0..5 random actions, `eval-points` a side).
What it does not share: the random streams (PyTorch's and numpy's, seeded
by --seed) and so the initial draws: --init sets the GCNs' initial
weights as `train-recon`'s `[architecture] gcn_init` does ("release", the
authors' GCN_layer initialisation, by default; "pytorch", nn.Linear's and
burn's default; "sphere"), so the two agree in distribution, not digit for
digit.

Needs `pip install torch mcap mcap-protobuf-support numpy`. Writes OUT.json
with the per-object CDs and prints the test's % of none after 0..5 with
95% CIs.
"""

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np
import torch

from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

sys.path.insert(0, str(Path(__file__).parent))
from recon_torch import MASK_EMPTY, MASK_NO_TOUCH, MASK_TOUCH, MASK_VISION, SLOT_VERTICES, Recon  # noqa: E402

ACTIONS = 50
BUDGET = 5
FINGERS = 4
# datasets/FORMAT.md, FingerTouch.outcome.
OUTCOME_TOUCH, OUTCOME_NO_TOUCH = 1, 2
# lib/touch-cnn/src/chart.rs: the flat 5 x 5 template in the sensor frame.
SPACING = 0.00436
TEMPLATE_DEPTH = 0.0175
TEMPLATE = np.array([[(c - 2.0) * SPACING, (2.0 - r) * SPACING, -TEMPLATE_DEPTH]
                     for r in range(5) for c in range(5)], dtype=np.float32)


def messages(path, topics):
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, channel, _, decoded in reader.iter_decoded_messages(topics=topics):
            yield channel.topic, decoded


def quaternion_matrix(qx, qy, qz, qw):
    return np.array([
        [1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qz * qw), 2 * (qx * qz + qy * qw)],
        [2 * (qx * qy + qz * qw), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qx * qw)],
        [2 * (qx * qz - qy * qw), 2 * (qy * qz + qx * qw), 1 - 2 * (qx * qx + qy * qy)],
    ], dtype=np.float64)


def pose_points(pose, points):
    r = quaternion_matrix(pose.qx, pose.qy, pose.qz, pose.qw)
    return (points.astype(np.float64) @ r.T + np.array([pose.px, pose.py, pose.pz])).astype(np.float32)


def load(root, manifest, wanted):
    """Per wanted object: ground truth [P, 3] and, per action, 4 slots of
    (class, vertices [25, 3]), as lib/recon/src/data.rs fills them."""
    stages = manifest["stages"]
    truth, charts, poses = {}, {}, {}
    # The ground truth is keyed by log time (object id * 1e9): read with times.
    for entry in stages["objects"]:
        with open(root / entry["file"], "rb") as f:
            reader = make_reader(f, decoder_factories=[DecoderFactory()])
            for _, _, message, m in reader.iter_decoded_messages(topics=["/object/ground_truth"]):
                oid = message.log_time // 1_000_000_000
                if oid in wanted:
                    truth[oid] = np.frombuffer(m.data, dtype=np.float32).reshape(-1, 3).copy()
    for entry in stages["touch_charts"]:
        for _, m in messages(root / entry["file"], ["/touch_charts"]):
            if m.object_id in wanted:
                charts[(m.object_id, m.action)] = {c.finger: (c.outcome, list(c.vertices)) for c in m.charts}
    for entry in stages["grasps"]:
        for _, m in messages(root / entry["file"], ["/grasp/outcome"]):
            if m.object_id in wanted:
                poses[(m.object_id, m.action)] = {t.finger: t.sensor_to_object for t in m.fingers}
    objects = {}
    for oid in wanted:
        slots = []
        for a in range(ACTIONS):
            per = []
            for finger in range(FINGERS):
                outcome, vertices = charts.get((oid, a), {}).get(finger, (None, []))
                if outcome == OUTCOME_NO_TOUCH:  # the template at the sensor pose
                    per.append((MASK_NO_TOUCH, pose_points(poses[(oid, a)][finger], TEMPLATE)))
                elif outcome == OUTCOME_TOUCH and len(vertices) == 3 * SLOT_VERTICES:
                    per.append((MASK_TOUCH, np.array(vertices, dtype=np.float32).reshape(-1, 3)))
                else:
                    per.append((MASK_EMPTY, np.zeros((SLOT_VERTICES, 3), dtype=np.float32)))
            slots.append(per)
        objects[oid] = (truth[oid], slots)
    return objects


class Batches:
    """Model inputs of instances (object id, actions)."""

    def __init__(self, g, objects):
        self.g, self.objects = g, objects
        self.vv, self.n, self.k = g["vision_vertices"], g["vertices"], g["slots"]
        faces = np.array(g["faces"], dtype=np.int64)
        self.vision_faces = faces[: g["vision_faces"]]
        per_slot = (len(faces) - g["vision_faces"]) // self.k
        self.slot_faces = [faces[g["vision_faces"] + s * per_slot: g["vision_faces"] + (s + 1) * per_slot]
                           for s in range(self.k)]

    def input(self, instances):
        b = len(instances)
        slots = np.zeros((b, self.k * SLOT_VERTICES, 3), dtype=np.float32)
        classes = np.full((b, self.n), MASK_EMPTY, dtype=np.int64)
        classes[:, : self.vv] = MASK_VISION
        touched = np.zeros((b, 1, self.k), dtype=np.float32)
        faces = []
        for i, (oid, actions) in enumerate(instances):
            chart_rows = self.objects[oid][1]
            f = [self.vision_faces]
            s = 0
            for a in actions:
                for cls, vertices in chart_rows[a]:
                    slots[i, s * SLOT_VERTICES:(s + 1) * SLOT_VERTICES] = vertices
                    classes[i, self.vv + s * SLOT_VERTICES: self.vv + (s + 1) * SLOT_VERTICES] = cls
                    if cls == MASK_TOUCH:
                        touched[i, 0, s] = 1.0
                        f.append(self.slot_faces[s])
                    s += 1
            faces.append(np.concatenate(f))
        return torch.from_numpy(slots), torch.from_numpy(classes), torch.from_numpy(touched), faces


def sample_surface(vertices, faces, count, generator):
    """`count` points drawn by area on the triangles `faces` of `vertices`
    [V, 3], differentiable in the vertices (the sqrt trick)."""
    f = torch.from_numpy(faces)
    a, b, c = vertices[f[:, 0]], vertices[f[:, 1]], vertices[f[:, 2]]
    area = torch.linalg.cross(b - a, c - a).norm(dim=1).detach() + 1e-12
    t = torch.multinomial(area, count, replacement=True, generator=generator)
    r1 = torch.rand(count, 1, generator=generator).sqrt()
    r2 = torch.rand(count, 1, generator=generator)
    return (1 - r1) * a[t] + r1 * (1 - r2) * b[t] + r1 * r2 * c[t]


def chamfer(p, q):
    d = torch.cdist(p, q).pow(2)
    return d.min(1).values.mean() + d.min(0).values.mean()


def instance_cds(model, batches, instances, truth_points, mesh_points, generator, even_truth):
    slots, classes, touched, faces = batches.input(instances)
    x = model(slots, classes, touched)
    cds = []
    for i, (oid, _) in enumerate(instances):
        cloud = batches.objects[oid][0]
        if even_truth and len(cloud) >= truth_points:
            idx = np.arange(truth_points) * len(cloud) // truth_points
        else:
            idx = torch.randint(len(cloud), (truth_points,), generator=generator).numpy()
        truth = torch.from_numpy(cloud[idx])
        cds.append(chamfer(sample_surface(x[i], faces[i], mesh_points, generator), truth))
    return torch.stack(cds)


def confidence(values):
    v = np.asarray(values, dtype=np.float64)
    n = len(v)
    if n < 2:
        return float(v.mean()), float("nan")
    from statistics import NormalDist  # noqa: F401 (t below)
    t = {9: 2.262, 19: 2.093, 39: 2.023, 99: 1.984}.get(n - 1, 1.96 + 2.4 / (n - 1))
    return float(v.mean()), float(t * v.std(ddof=1) / math.sqrt(n))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("dataset")
    ap.add_argument("graph")
    ap.add_argument("out")
    ap.add_argument("--epochs", type=int, default=20)
    ap.add_argument("--batch", type=int, default=4)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--mesh-points", type=int, default=1000)
    ap.add_argument("--truth-points", type=int, default=1000)
    ap.add_argument("--eval-points", type=int, default=3000)
    ap.add_argument("--sphere-radius", type=float, default=0.16)
    ap.add_argument("--locality", action="store_true", help="the mid preset's touch locality (5 cm)")
    ap.add_argument("--init", choices=["release", "pytorch", "sphere"], default="release",
                    help="the GCNs' initial weights (train-recon's [architecture] gcn_init)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--max-train", type=int, default=0)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    rng = np.random.default_rng(args.seed)
    generator = torch.Generator().manual_seed(args.seed)

    g = json.loads(Path(args.graph).read_text())
    scale = args.sphere_radius / 0.25
    g["initial"] = [[c * scale if i < g["vision_vertices"] else c for c in p] for i, p in enumerate(g["initial"])]
    root = Path(args.dataset)
    manifest = json.loads((root / "manifest.json").read_text())
    splits = manifest["splits"]
    train_ids = splits["reconstruction_train"][: args.max_train or None]
    wanted = set(train_ids) | set(splits["validation"]) | set(splits["test"])
    t0 = time.time()
    objects = load(root, manifest, wanted)
    print(f"twin: {len(train_ids)} training, {len(splits['validation'])} validation, "
          f"{len(splits['test'])} test objects read in {time.time() - t0:.0f} s", flush=True)
    batches = Batches(g, objects)
    model = Recon(g, vision=False, local=args.locality)
    for gcn in (model.first, model.second):
        gcn.start(args.init)
    opt = torch.optim.Adam(model.parameters(), lr=args.lr)

    def draw(n):
        return list(rng.permutation(ACTIONS)[:n])

    validation = [(oid, draw(int(rng.integers(0, BUDGET + 1)))) for oid in splits["validation"]]
    best, best_state, curve = float("inf"), None, []
    steps = 0
    for epoch in range(args.epochs):
        t = time.time()
        instances = [(oid, draw(int(rng.integers(0, BUDGET + 1)))) for oid in train_ids]
        order = rng.permutation(len(instances))
        logs = []
        model.train()
        for s in range(0, len(order), args.batch):
            chunk = [instances[i] for i in order[s:s + args.batch]]
            cds = instance_cds(model, batches, chunk, args.truth_points, args.mesh_points, generator, False)
            loss = cds.clamp_min(1e-12).log().mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
            logs.append(loss.item())
            steps += 1
        with torch.no_grad():
            val_gen = torch.Generator().manual_seed(args.seed + 1)
            v = []
            for s in range(0, len(validation), args.batch):
                v.append(instance_cds(model, batches, validation[s:s + args.batch], args.truth_points,
                                      args.mesh_points, val_gen, True))
            val = torch.cat(v).mean().item()
        train = math.exp(sum(logs) / len(logs))
        better = val < best
        if better:
            best = val
            best_state = {k: p.clone() for k, p in model.state_dict().items()}
        curve.append({"epoch": epoch, "train": train, "validation": val})
        print(f"twin: epoch {epoch}: train {train:.4e}, validation {val:.4e}{' (best)' if better else ''} "
              f"({time.time() - t:.1f} s, {steps} steps)", flush=True)
    model.load_state_dict(best_state)
    per_object = []
    with torch.no_grad():
        test_gen = torch.Generator().manual_seed(args.seed + 2)
        for oid in splits["test"]:
            order = draw(BUDGET)
            instances = [(oid, order[:n]) for n in range(BUDGET + 1)]
            cds = instance_cds(model, batches, instances, args.eval_points, args.eval_points, test_gen, True)
            per_object.append([float(c) for c in cds])
    pct = [[100 * c[k] / c[0] for c in per_object] for k in range(BUDGET + 1)]
    summary = [confidence(p) for p in pct]
    print("twin test (%d objects): CD after 0..5 random actions, %% of 0: %s" % (
        len(per_object), " | ".join(f"{m:.1f} ± {h:.1f}" for m, h in summary)))
    print("twin test: mean CD after 0..5 (m²): " + " | ".join(
        f"{np.mean([c[k] for c in per_object]):.3e}" for k in range(BUDGET + 1)))
    Path(args.out).write_text(json.dumps({
        "torch": torch.__version__, "args": vars(args), "steps": steps, "curve": curve,
        "best_validation": best, "test": {"objects": splits["test"], "per_object": per_object,
                                          "percent_of_none": summary}}, indent=1))


if __name__ == "__main__":
    main()
