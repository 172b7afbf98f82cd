"""Reads an activetouch dataset with the official Python `mcap` reader and
`mcap-protobuf-support`, using only the schemas embedded in the files, and
checks it against manifest.json; in format version 2 it also recovers every
touch's image and local points from the stored depth code as
datasets/FORMAT.md describes, with numpy and no activetouch code:

    python tests/python/read_dataset.py DATASET_DIR [EXPECTED_DIR]

EXPECTED_DIR (optional) holds touches as activetouch's own reader returns
them, `<object>_<action>_<finger>.image` (121 x 121 x 3 bytes) and
`.points` (float32 x, y, z), which the recovered ones must equal (images
within 1 per channel, points within 1 micrometre).

Needs `pip install mcap mcap-protobuf-support numpy pillow`. Exits non-zero
with a message naming the file on any disagreement.
"""

import hashlib
import io
import json
import sys
from collections import Counter
from pathlib import Path

import numpy as np
from PIL import Image

from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory


def fail(message):
    print(f"read_dataset.py: {message}", file=sys.stderr)
    sys.exit(1)


# The touch formula's constants (datasets/FORMAT.md, stage grasps).
MAX_DEPTH = np.float32(0.025)
LIGHTS = np.array([[-0.5, 0.5, 1.0], [1.3, -0.4, 1.0], [1.3, 1.4, 1.0]], dtype=np.float32)
# Touches recovered from depth codes: how many, and those EXPECTED_DIR names.
RECOVERED = {}
WANTED = set()
COUNTS = Counter()


def depth_metres(code):
    """float32(v) x float32(1e-6), 0 where v = 0."""
    return code.astype(np.float32) * np.float32(1e-6)


def local_points(code, pose):
    """One object-frame point per contact pixel, row-major."""
    rows, cols = np.nonzero(code)
    d = depth_metres(code)[rows, cols].astype(np.float64)
    t = np.tan(np.radians(20.0))
    camera = np.stack([d * (cols - 60) / 60 * t, -d * (rows - 60) / 60 * t, -d], axis=1)
    x, y, z, w = pose.qx, pose.qy, pose.qz, pose.qw
    n = np.sqrt(x * x + y * y + z * z + w * w)
    x, y, z, w = x / n, y / n, z / n, w / n
    rotation = np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])
    return camera @ rotation.T + np.array([pose.px, pose.py, pose.pz])


def touch_image(code):
    """The touch formula of assets/paper.md section 3 on the depth code."""
    m = MAX_DEPTH
    d = depth_metres(code)
    no_contact = code == 0
    g = np.where(no_contact, np.float32(0), (m - d) * np.float32(6) / m).astype(np.float32)
    h = (g / np.float32(30) + np.float32(0.4)).astype(np.float32)
    if no_contact.any():
        padded = np.pad(h.astype(np.float64), 3, mode="symmetric")
        windows = np.lib.stride_tricks.sliding_window_view(padded, (7, 7))
        mean = (windows.sum(axis=(2, 3)) / 49.0).astype(np.float32)
        h = np.where(no_contact, mean, h)
    hy, hx = np.gradient(h)
    hx, hy = hx.astype(np.float32), hy.astype(np.float32)
    size = h.shape[0]
    rows = (np.arange(size, dtype=np.float32) / np.float32(121))[:, None]
    cols = (np.arange(size, dtype=np.float32) / np.float32(121))[None, :]
    nz = hx * hx + hy * hy + np.float32(1)
    channels = []
    for light in LIGHTS:
        l0, l1, l2 = light[0] - rows, light[1] - cols, light[2] - h
        length2 = l0 * l0 + l1 * l1 + l2 * l2
        dot = -hx * l0 - hy * l1 + l2
        value = np.float32(2) * dot / np.sqrt(nz * length2)
        channels.append((np.float32(255) * np.clip(value, 0, 1)).astype(np.uint8))
    return np.stack(channels, axis=2)


def main(root, expected=None):
    root = Path(root)
    if expected is not None:
        WANTED.update(tuple(int(k) for k in f.stem.split("_"))
                      for f in Path(expected).glob("*.image"))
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
    if expected is not None:
        compare(Path(expected))
    print("read_dataset.py: ok;", ", ".join(f"{k} {v}" for k, v in sorted(seen.items())))
    if COUNTS["recovered"]:
        print(f"read_dataset.py: {COUNTS['recovered']} touches recovered from their depth codes")


def compare(expected):
    """The recovered touches equal activetouch's reader's (EXPECTED_DIR)."""
    files = sorted(expected.glob("*.image"))
    if not files:
        fail(f"{expected}: no expected touches")
    exact = total = 0
    for image_file in files:
        key = tuple(int(k) for k in image_file.stem.split("_"))
        if key not in RECOVERED:
            fail(f"{image_file}: touch {key} was not recovered from a depth code")
        image, points = RECOVERED[key]
        want = np.frombuffer(image_file.read_bytes(), np.uint8).reshape(121, 121, 3)
        difference = np.abs(image.astype(int) - want.astype(int))
        if difference.max() > 1:
            fail(f"{image_file}: recovered image differs by up to {difference.max()}")
        exact += int((difference == 0).sum())
        total += difference.size
        want_points = np.frombuffer(image_file.with_suffix(".points").read_bytes(), np.float32)
        want_points = want_points.reshape(-1, 3)
        if want_points.shape != points.shape:
            fail(f"{image_file}: {len(points)} recovered points, expected {len(want_points)}")
        error = np.abs(points - want_points).max(initial=0.0)
        if error > 1e-6:
            fail(f"{image_file}: recovered points differ by up to {error} m")
    print(f"read_dataset.py: {len(files)} touches equal activetouch's reader "
          f"({exact / total:.4%} of image values exactly, the rest within 1)")


OUTCOMES = {}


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
        OUTCOMES[log_time] = m
    elif topic.endswith("/depth"):
        finger = ["index", "middle", "ring", "thumb"].index(topic.split("/")[2])
        outcome = OUTCOMES.get(log_time)
        if outcome is None:
            fail(f"{path}: {topic} at {log_time} comes before its grasp outcome")
        f = outcome.fingers[finger]
        if m.format != "png":
            fail(f"{path}: {topic} format {m.format}, expected png")
        png = Image.open(io.BytesIO(m.data))
        code = np.asarray(png, dtype=np.uint16)
        if code.shape != (121, 121) or png.mode not in ("I;16", "I;16B", "I"):
            fail(f"{path}: {topic} is {png.mode} {code.shape}, expected 121 x 121 16-bit")
        if code.max() > 24999 or np.count_nonzero(code) != f.contact_pixels or f.outcome != 1:
            fail(f"{path}: {topic} has {np.count_nonzero(code)} contact pixels, "
                 f"the outcome {f.outcome} with {f.contact_pixels}")
        points = local_points(code, f.sensor_to_object)
        image = touch_image(code)
        if len(points) != f.contact_pixels or image.shape != (121, 121, 3):
            fail(f"{path}: {topic} at {log_time}: recovered {len(points)} points")
        COUNTS["recovered"] += 1
        if (obj, outcome.action, finger) in WANTED:
            RECOVERED[(obj, outcome.action, finger)] = (image, points)
    elif topic == "/vision/camera":
        if (m.width, m.height) != (256, 256) or abs(m.fov_y_degrees - 60) > 1e-9:
            fail(f"{path}: camera {m}")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2] if len(sys.argv) > 2 else None)
