"""Reads an activetouch dataset with the official Python `mcap` reader and
`mcap-protobuf-support`, using only the schemas embedded in the files, and
checks it against manifest.json:

    python tests/python/read_dataset.py DATASET_DIR

Needs `pip install mcap mcap-protobuf-support`. Exits non-zero with a message
naming the file on any disagreement.
"""

import hashlib
import json
import sys
from collections import Counter
from pathlib import Path

from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory


def fail(message):
    print(f"read_dataset.py: {message}", file=sys.stderr)
    sys.exit(1)


def main(root):
    root = Path(root)
    manifest = json.loads((root / "manifest.json").read_text())
    assert manifest["format"] == "activetouch-dataset", manifest["format"]
    seen = Counter()
    for stage, shards in manifest["stages"].items():
        for entry in shards:
            path = root / entry["file"]
            data = path.read_bytes()
            if hashlib.sha256(data).hexdigest() != entry["sha256"]:
                fail(f"{path}: SHA-256 differs from the manifest")
            counts = Counter()
            with open(path, "rb") as f:
                reader = make_reader(f, decoder_factories=[DecoderFactory()])
                for schema, channel, message, decoded in reader.iter_decoded_messages():
                    counts[channel.topic] += 1
                    seen[schema.name] += 1
                    check(path, channel.topic, message.log_time, decoded, entry)
            if dict(counts) != entry["messages"]:
                fail(f"{path}: counts {dict(counts)} != manifest {entry['messages']}")
    for split, ids in manifest["splits"].items():
        if any(i >= manifest["objects"] for i in ids):
            fail(f"split {split} has an id out of range")
    print("read_dataset.py: ok;", ", ".join(f"{k} {v}" for k, v in sorted(seen.items())))


def check(path, topic, log_time, m, entry):
    obj = log_time // 1_000_000_000
    if not entry["first_object"] <= obj < entry["end_object"]:
        fail(f"{path}: {topic} at {log_time} is outside the shard's objects")
    if topic == "/object/info":
        if m.object_id != obj or m.split == "":
            fail(f"{path}: bad ObjectInfo {m}")
    elif topic == "/object/mesh":
        tri = m.entities[0].triangles[0]
        if len(tri.indices) % 3 or max(tri.indices) >= len(tri.points):
            fail(f"{path}: mesh indices out of range")
    elif topic.endswith("/image"):
        if m.encoding != "rgb8" or len(m.data) != m.width * m.height * 3:
            fail(f"{path}: {topic} image is not {m.width}x{m.height} rgb8")
    elif topic.endswith("/points") or topic == "/object/ground_truth":
        if m.point_stride != 12 or [f.name for f in m.fields] != ["x", "y", "z"]:
            fail(f"{path}: {topic} is not float32 x, y, z")
        if len(m.data) % 12:
            fail(f"{path}: {topic} has a partial point")
    elif topic == "/grasp/outcome":
        if m.object_id != obj or not 0 <= m.action < 50 or len(m.fingers) != 4:
            fail(f"{path}: bad GraspOutcome for object {obj}")
        names = [f.finger_name for f in m.fingers]
        if names != ["index", "middle", "ring", "thumb"]:
            fail(f"{path}: fingers {names}")
    elif topic == "/vision/camera":
        if (m.width, m.height) != (256, 256) or abs(m.fov_y_degrees - 60) > 1e-9:
            fail(f"{path}: camera {m}")


if __name__ == "__main__":
    main(sys.argv[1])
