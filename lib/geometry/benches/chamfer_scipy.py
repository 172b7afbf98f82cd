"""scipy's cKDTree on the clouds of benches/chamfer.rs, for comparison.

Not part of the test suite. Run:
    python3 -m venv /tmp/v && /tmp/v/bin/pip install numpy scipy
    cargo run --release -p activetouch-geometry --example export_bench_clouds -- /tmp/clouds
    /tmp/v/bin/python lib/geometry/benches/chamfer_scipy.py /tmp/clouds
"""
import sys
import time

import numpy as np
from scipy.spatial import cKDTree


def chamfer(a, b, workers):
    ta, tb = cKDTree(a), cKDTree(b)
    da, _ = tb.query(a, workers=workers)
    db, _ = ta.query(b, workers=workers)
    return np.mean(da**2) + np.mean(db**2)


def main(folder):
    a = np.fromfile(f"{folder}/a.f32", dtype=np.float32).reshape(-1, 3)
    for name in ["same_surface", "gap_5mm", "gap_3cm"]:
        b = np.fromfile(f"{folder}/{name}.f32", dtype=np.float32).reshape(-1, 3)
        for workers in [1, -1]:
            times = []
            for _ in range(20):
                t = time.perf_counter()
                cd = chamfer(a, b, workers)
                times.append(time.perf_counter() - t)
            print(f"{name:>13} workers={workers:>2}: median {1e3 * np.median(times):6.1f} ms (CD {cd:.4e})")


if __name__ == "__main__":
    main(sys.argv[1])
