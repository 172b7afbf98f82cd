"""The touch CNN of Table 5 in PyTorch, timed like
lib/touch-cnn/benches/touch_cnn.rs: forward + backward + Adam on batches of 32
random 121x121x3 images. Not part of the test suite:

    python3 -m venv /tmp/torch && /tmp/torch/bin/pip install torch

(PyPI's wheel, with its CUDA libraries: about 3 GB; it runs on the CPU here.)
    /tmp/torch/bin/python tests/python/touch_cnn_torch.py [threads]
"""

import sys
import os
import time

import torch
from torch import nn

CONVS = [(3, 8, 2)] + [(8, 8, 1)] * 3 + [(8, 16, 2)] + [(16, 16, 1)] * 3 + [(16, 32, 2)] + \
    [(32, 32, 1)] * 3 + [(32, 64, 2)] + [(64, 64, 1)] * 3 + [(64, 128, 2)] + [(128, 128, 1)] * 3
FCS = [2048, 2048, 1024, 512, 256, 128, 75, 75]


class TouchCnn(nn.Module):
    def __init__(self):
        super().__init__()
        layers = []
        for i, o, s in CONVS:
            layers += [nn.Conv2d(i, o, 5, stride=s, padding=2), nn.BatchNorm2d(o), nn.ReLU()]
        self.convs = nn.Sequential(*layers)
        fcs = []
        for k, (i, o) in enumerate(zip(FCS, FCS[1:])):
            fcs.append(nn.Linear(i, o))
            if k < len(FCS) - 2:
                fcs.append(nn.ReLU())
        self.fcs = nn.Sequential(*fcs)

    def forward(self, x):
        return self.fcs(self.convs(x).flatten(1)).view(-1, 25, 3) * 0.01


def main():
    threads = int(sys.argv[1]) if len(sys.argv) > 1 else 2
    torch.set_num_threads(threads)
    torch.manual_seed(0)
    model = TouchCnn()
    print("parameters:", sum(p.numel() for p in model.parameters()))
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    times = []
    steps = int(os.environ.get("ACTIVETOUCH_BENCH_STEPS", "7"))
    for step in range(steps + 1):
        x = torch.rand(32, 3, 121, 121)
        t = time.perf_counter()
        loss = model(x).pow(2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        if step > 0:
            times.append(time.perf_counter() - t)
    median = sorted(times)[len(times) // 2]
    print(f"touch CNN (Table 5), batch 32, PyTorch {torch.__version__} on {threads} threads: "
          f"{median:.3f} s per training step ({32 / median:.1f} images/s; median of {steps})")


if __name__ == "__main__":
    main()
