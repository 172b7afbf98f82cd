"""The reconstruction model of the mid presets
(assets/configs/recon_mid_SETTING.toml: their GCN, batch size, the touch
locality, its touch planes and the output layer off the touch edges) in
PyTorch, timed like
`ACTIVETOUCH_BENCH_TWIN=DIR cargo bench -p activetouch-recon --bench recon`:
one training step (forward, backward, Adam, lr 1e-3) with every one of the
20 touch slots filled by a random chart, random images, and the mean squared
vertex position as the loss. The graph (vertices, edges, borders, slot
centres, initial sphere) and the model's shape are what the Rust bench
writes to DIR/graph_SETTING.json, so both sides run the same network on the
same shapes. Not part of the test suite; `tools/bench-vs-pytorch.sh` runs it:

    python recon_torch.py DIR [threads]
"""

import json
import math
import sys
import os
import time

import torch
from torch import nn
import torch.nn.functional as F

SLOT_VERTICES = 25
FREQUENCIES = 10
# lib/recon/src/layers.rs: the mask classes.
MASK_EMPTY, MASK_NO_TOUCH, MASK_TOUCH, MASK_VISION = 0, 1, 2, 3
# Table 6: (in, out, padding, stride); the outputs of layers 1, 5, 9, 13 pooled.
IMAGE_LAYERS = [(3, 6, 2, 1), (6, 6, 1, 1), (6, 16, 1, 2), (16, 16, 1, 1), (16, 6, 1, 1),
                (6, 16, 1, 1), (16, 32, 1, 2), (32, 32, 1, 1), (32, 32, 1, 1), (32, 32, 1, 1),
                (32, 64, 1, 2), (64, 64, 1, 1), (64, 64, 1, 1), (64, 64, 1, 1)]
POOLED = [1, 5, 9, 13]
IMAGE = 256


def frequency(i):
    return math.pi if i == 0 else 2.0 * math.pi * i


class Graph:
    """The row-normalised adjacency of lib/recon/src/graph.rs: self
    loops, the charts' edges, and every slot centre joined to every vision
    border vertex (all slots filled)."""

    def __init__(self, g, vision_only=False, joins=True):
        """`joins`: the slot centres joined to the vision charts' borders
        (False: every vertex, no touch edge, as `touch_edges =
        "hidden_layers"` gives the output layer)."""
        n = g["vision_vertices"] if vision_only else g["vertices"]
        edges = g["edges"][: g["vision_edges"]] if vision_only else g["edges"]
        self.n = n
        e = torch.tensor(edges, dtype=torch.long).t()
        rows = torch.cat([torch.arange(n), e[1]])
        cols = torch.cat([torch.arange(n), e[0]])
        self.adjacency = torch.sparse_coo_tensor(
            torch.stack([rows, cols]), torch.ones(rows.shape[0]), (n, n),
            check_invariants=False).coalesce()
        degree = torch.ones(n).index_add_(0, e[1], torch.ones(e.shape[1]))
        self.border = None
        if not vision_only:
            self.centre_index = torch.tensor(g["slot_centres"])
        if not vision_only and joins:
            border = torch.tensor(g["vision_border"][:n], dtype=torch.float32)
            centres = torch.zeros(n)
            centres[torch.tensor(g["slot_centres"])] = 1.0
            degree += border * len(g["slot_centres"]) + centres * border.sum()
            self.border = border.view(1, n, 1)
            self.centres = centres.view(1, n, 1)
        self.degree = degree.view(1, n, 1)

    def aggregate(self, y, local=None):
        b, n, f = y.shape
        flat = y.transpose(0, 1).reshape(n, b * f)
        total = torch.sparse.mm(self.adjacency, flat).reshape(n, b, f).transpose(0, 1)
        if self.border is not None:
            over_centres = (y * self.centres).sum(1, keepdim=True)
            over_borders = (y * self.border).sum(1, keepdim=True)
            total = total + self.border * over_centres + self.centres * over_borders
        if local is None:
            return total / self.degree
        weights, row_sums = local
        heard = weights @ y[:, self.centre_index]
        return (total + heard) / (self.degree + row_sums)


def nerf(points):
    parts = [points]
    for i in range(FREQUENCIES):
        scaled = points * frequency(i)
        parts += [torch.sin(scaled), torch.cos(scaled)]
    return torch.cat(parts, 2)


class Positional(nn.Module):
    def __init__(self, width):
        super().__init__()
        widths = [3 + 6 * FREQUENCIES, max(width // 4, 1), max(width // 2, 1), width]
        self.layers = nn.ModuleList(nn.Linear(a, b) for a, b in zip(widths, widths[1:]))

    def forward(self, p):
        h = nerf(p)
        for i, layer in enumerate(self.layers):
            h = layer(h)
            if i < len(self.layers) - 1:
                h = F.relu(h)
        return h


class ZnGcn(nn.Module):
    def __init__(self, inputs, outputs, layers=4, hidden=64, shared=0.33):
        super().__init__()
        widths = [inputs] + [hidden] * (layers - 1) + [outputs]
        self.layers = nn.ModuleList(nn.Linear(a, b) for a, b in zip(widths, widths[1:]))
        self.k = min(max(round(shared * hidden), 1), hidden)

    def start(self, init, output_scale=0.01):
        """Sets the initial weights: "release" (the authors' GCN_layer:
        weights U(±1.8/√(in + 1)), biases U(±0.1)), "pytorch" (nn.Linear's
        default, U(±1/√in) both) or "sphere" (hidden weights U(±√(6/in)),
        biases 0, the output layer's weights PyTorch's times output_scale),
        as `train-recon`'s `[architecture] gcn_init`."""
        with torch.no_grad():
            for i, layer in enumerate(self.layers):
                fan_in = layer.weight.shape[1]
                last = i == len(self.layers) - 1
                if init == "release":
                    bound = 1.8 / math.sqrt(fan_in + 1)
                    layer.weight.uniform_(-bound, bound)
                    layer.bias.uniform_(-0.1, 0.1)
                elif init == "sphere":
                    bound = output_scale / math.sqrt(fan_in) if last else math.sqrt(6.0 / fan_in)
                    layer.weight.uniform_(-bound, bound)
                    layer.bias.zero_()
                elif init != "pytorch":
                    raise ValueError(f"unknown init {init!r}")

    def forward(self, x, graph, local=None, output_graph=None):
        h = x
        for i, layer in enumerate(self.layers):
            y = layer(h)
            if i == len(self.layers) - 1:
                return (output_graph or graph).aggregate(y, local)
            h = F.relu(torch.cat([graph.aggregate(y[..., : self.k], local), y[..., self.k:]], 2))


class ImageCnn(nn.Module):
    def __init__(self):
        super().__init__()
        self.convs = nn.ModuleList(nn.Conv2d(i, o, 5, stride=s, padding=p) for i, o, p, s in IMAGE_LAYERS)
        self.norms = nn.ModuleList(nn.BatchNorm2d(o) for _, o, _, _ in IMAGE_LAYERS)

    def forward(self, x):
        maps = []
        for i, (conv, norm) in enumerate(zip(self.convs, self.norms)):
            x = F.relu(norm(conv(x)))
            if i in POOLED:
                maps.append(x)
        return maps


def pool(maps, points, rotation, translation, tan_half_fov):
    cam = points @ rotation.transpose(1, 2) + translation.unsqueeze(1)
    depth = (-cam[..., 2]).clamp_min(1e-3)
    c = (IMAGE - 1) / 2.0
    scale = c / tan_half_fov
    col = cam[..., 0] / depth * scale + c
    row = -cam[..., 1] / depth * scale + c
    # grid_sample's coordinates, align_corners=True: -1 and 1 are the corner pixels.
    grid = torch.stack([col / (IMAGE - 1) * 2 - 1, row / (IMAGE - 1) * 2 - 1], 2).unsqueeze(2)
    parts = [F.grid_sample(m, grid.clamp(-1, 1), align_corners=True).squeeze(3).transpose(1, 2)
             for m in maps]
    return torch.cat(parts, 2)


class Recon(nn.Module):
    """The model of lib/recon/src/model.rs; `local`: the touch locality
    (the mid preset's departure) or the paper's graph alone."""

    def __init__(self, g, vision, local=True):
        super().__init__()
        m = g["model"]
        if m["locality_paths"] != "both" or m["locality_weights"] != "softmax":
            raise ValueError(f"the twin has the softmax locality on both paths only: {m}")
        if m["touch_edges"] not in ("all_layers", "hidden_layers"):
            raise ValueError(f"the twin has no touch_edges = {m['touch_edges']!r}")
        self.local = local
        self.sigma = m["sigma"]
        self.planes = m["touch_planes"]
        f = 118 if vision else 50
        self.vision = vision
        self.g = g
        self.graph = Graph(g)
        self.output_graph = Graph(g, joins=False) if m["touch_edges"] == "hidden_layers" else None
        self.vision_graph = Graph(g, vision_only=True) if vision else None
        self.positional = Positional(f)
        self.mask = nn.Embedding(4, f)
        shape = dict(layers=m["layers"], hidden=m["hidden"], shared=m["shared"])
        self.first = ZnGcn(f + 3 if vision else f, 3, **shape)
        self.second = ZnGcn(f, 3, **shape)
        self.offsets = nn.Linear(7 if self.planes else 3, f)
        # The slot charts' middle row and column (5 x 5, row-major), their centre.
        vv, side = g["vision_vertices"], 5
        at = lambda offset: torch.tensor([vv + s * SLOT_VERTICES + offset for s in range(g["slots"])])
        row = col = 2
        self.across = (at(row * side), at(row * side + side - 1))
        self.down = (at(col), at((side - 1) * side + col))
        self.chart_centre = at(12)
        if vision:
            self.first_cnn, self.second_cnn = ImageCnn(), ImageCnn()
        vv = g["vision_vertices"]
        movable = torch.zeros(1, g["vertices"], 1)
        movable[:, :vv] = 1.0
        self.movable = movable
        self.sphere = torch.tensor(g["initial"][:vv], dtype=torch.float32).unsqueeze(0)

    def normals(self, x):
        """Every slot's unit chart normal, pointing away from the origin
        (lib/recon/src/locality.rs: slot_normals)."""
        across = x[:, self.across[1]] - x[:, self.across[0]]
        down = x[:, self.down[1]] - x[:, self.down[0]]
        cross = torch.cross(across, down, dim=2)
        length = cross.pow(2).sum(2, keepdim=True).sqrt()
        unit = cross / length.clamp_min(1e-12) * (length > 1e-12).float()
        outward = (unit * x[:, self.chart_centre]).sum(2, keepdim=True)
        return unit * ((outward >= 0).float() * 2 - 1)

    def locality(self, x, touched):
        vv = self.g["vision_vertices"]
        sigma = self.sigma
        x = x.detach()
        p = x[:, :vv]
        c = x[:, self.graph.centre_index]
        d2 = (p * p).sum(2, keepdim=True) + (c * c).sum(2).unsqueeze(1) - 2 * p @ c.transpose(1, 2)
        logits = -d2 / sigma ** 2 + (touched - 1.0) * 1e9
        any_touch = touched.sum(2, keepdim=True).clamp_max(1.0)
        w = torch.softmax(logits, 2) * any_touch
        offsets = (w @ c - p * any_touch) / sigma
        if self.planes:
            n = self.normals(x)
            normal = w @ n
            cn = (c * n).sum(2).unsqueeze(1)
            signed = p @ n.transpose(1, 2) - cn
            distance = (w * signed).sum(2, keepdim=True) / sigma
            offsets = torch.cat([offsets, normal, distance], 2)
        b, n = x.shape[0], x.shape[1]
        weights = torch.cat([w, torch.zeros(b, n - vv, w.shape[2])], 1)
        on_vision = self.offsets(offsets)
        features = torch.cat([on_vision, torch.zeros(b, n - vv, on_vision.shape[2])], 1)
        return (weights, weights.sum(2, keepdim=True)), features

    def forward(self, slots, classes, touched, images=None, rotation=None, translation=None, tan=None):
        b = slots.shape[0]
        vision = self.sphere.expand(b, -1, -1)
        if self.vision:
            first_maps, second_maps = self.first_cnn(images), self.second_cnn(images)
            features = torch.cat([pool(first_maps, vision, rotation, translation, tan), vision], 2)
            vision = vision + self.first(features, self.vision_graph)
            steps = [self.second, self.second]
        else:
            steps = [self.first, self.second, self.second]
        x = torch.cat([vision, slots], 1)
        for gcn in steps:
            local, offsets = self.locality(x, touched) if self.local else (None, 0.0)
            features = self.positional(x) + self.mask(classes) + offsets
            if self.vision:
                features = features + pool(second_maps, x, rotation, translation, tan)
            x = x + gcn(features, self.graph, local, self.output_graph) * self.movable
        return x


def main():
    folder = sys.argv[1]
    threads = int(sys.argv[2]) if len(sys.argv) > 2 else 2
    steps = int(os.environ.get("ACTIVETOUCH_BENCH_STEPS", "7"))
    torch.set_num_threads(threads)
    torch.manual_seed(0)
    print(f"reconstruction model (the mid presets, assets/configs/recon_mid_SETTING.toml), "
          f"PyTorch {torch.__version__} on {threads} threads, {steps} steps after one warm-up:")
    for setting in ["t_g", "vt_g"]:
        with open(f"{folder}/graph_{setting}.json") as f:
            g = json.load(f)
        vision = setting.startswith("vt")
        model = Recon(g, vision)
        m = g["model"]
        batch = m["batch"]
        opt = torch.optim.Adam(model.parameters(), lr=1e-3)
        vv, n, k = g["vision_vertices"], g["vertices"], g["slots"]
        slots = (torch.rand(batch, k * SLOT_VERTICES, 3) - 0.5) * 0.5
        classes = torch.full((batch, n), MASK_TOUCH, dtype=torch.long)
        classes[:, :vv] = MASK_VISION
        touched = torch.ones(batch, 1, k)
        extra = {}
        if vision:
            extra = dict(images=torch.rand(batch, 3, IMAGE, IMAGE),
                         rotation=torch.eye(3).expand(batch, 3, 3),
                         translation=torch.tensor([0.0, 0.0, -0.42]).expand(batch, 3),
                         tan=0.577)
        times = []
        for step in range(steps + 1):
            t = time.perf_counter()
            loss = model(slots, classes, touched, **extra).pow(2).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
            if step > 0:
                times.append(time.perf_counter() - t)
        median = sorted(times)[len(times) // 2]
        print(f"  {setting:5} pytorch {median:.3f} s per step ({n} vertices, "
              f"GCN {m['layers']} x {m['hidden']}, batch {batch}; median of {steps})")


if __name__ == "__main__":
    main()
