"""The sampling floor of a Chamfer distance at N points a side: each object's
ground truth against itself, N evenly spaced cloud points (as `train-recon`'s
validation takes them) against N other points of the cloud (a perfect
prediction sampled as the validation samples one), at 1000 and 3000 a side,
over the first 20 reconstruction_train objects (the memorisation test's) and
the test split:

    python tests/python/chamfer_floor.py [DATASET]   # default output/mid/dataset

Needs `pip install mcap mcap-protobuf-support numpy`."""
import json, sys
from pathlib import Path
import numpy as np
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory
root = Path(sys.argv[1] if len(sys.argv) > 1 else "output/mid/dataset")
manifest = json.loads((root / "manifest.json").read_text())
splits = manifest["splits"]
want = {"train20": splits["reconstruction_train"][:20], "test": splits["test"]}
ids = set(want["train20"]) | set(want["test"])
truth = {}
for entry in manifest["stages"]["objects"]:
    with open(root / entry["file"], "rb") as f:
        r = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, _, message, m in r.iter_decoded_messages(topics=["/object/ground_truth"]):
            oid = message.log_time // 1_000_000_000
            if oid in ids:
                truth[oid] = np.frombuffer(m.data, dtype=np.float32).reshape(-1, 3).astype(np.float64)
rng = np.random.default_rng(0)
def nn2(a, b):
    out = np.empty(len(a))
    for s in range(0, len(a), 500):
        d = ((a[s:s+500, None, :] - b[None, :, :]) ** 2).sum(-1); out[s:s+500] = d.min(1)
    return out
for name, objs in want.items():
    for n in (1000, 3000):
        cds = []
        for oid in objs:
            c = truth[oid]
            even = c[(np.arange(n) * len(c)) // n]
            other = c[rng.integers(0, len(c), n)]
            cds.append(nn2(even, other).mean() + nn2(other, even).mean())
        cds = np.array(cds)
        print(f"{name}: {n} a side: floor CD {cds.mean():.3e} ± {1.96*cds.std(ddof=1)/np.sqrt(len(cds)):.1e} m² (min {cds.min():.2e}, max {cds.max():.2e})")
