#!/usr/bin/env python3
"""Writes the binary fixtures of tests/io.rs: cube_binary.stl,
broken_truncated.stl and cube_binary.ply. Run from this folder; the output is
committed, so this only documents how the bytes were made."""

import struct

# Unit cube [0,1]^3, quads counter-clockwise seen from outside (as cube.off).
V = [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0),
     (0, 0, 1), (1, 0, 1), (1, 1, 1), (0, 1, 1)]
QUADS = [((0, 3, 2, 1), (0, 0, -1)), ((4, 5, 6, 7), (0, 0, 1)),
         ((0, 1, 5, 4), (0, -1, 0)), ((3, 7, 6, 2), (0, 1, 0)),
         ((0, 4, 7, 3), (-1, 0, 0)), ((1, 2, 6, 5), (1, 0, 0))]


def triangles():
    for (a, b, c, d), n in QUADS:
        yield (a, b, c), n
        yield (a, c, d), n


def stl_facets():
    out = b""
    for tri, n in triangles():
        out += struct.pack("<3f", *n)
        for i in tri:
            out += struct.pack("<3f", *V[i])
        out += struct.pack("<H", 0)
    return out


header = b"binary STL: unit cube, 12 triangles".ljust(80, b"\0")
facets = stl_facets()
with open("cube_binary.stl", "wb") as f:
    f.write(header + struct.pack("<I", 12) + facets)

# Announces 12 triangles, holds 5 and a half.
with open("broken_truncated.stl", "wb") as f:
    f.write(b"truncated binary STL".ljust(80, b"\0") + struct.pack("<I", 12)
            + facets[:5 * 50 + 25])

# Binary little endian PLY: double coordinates after other properties,
# `vertex_index` as a list of uint, a face element that comes first.
ply_header = (
    "ply\n"
    "format binary_little_endian 1.0\n"
    "comment unit cube, quads counter-clockwise seen from outside\n"
    "element face 6\n"
    "property uchar flags\n"
    "property list uchar uint vertex_index\n"
    "element vertex 8\n"
    "property float nx\n"
    "property double z\n"
    "property double x\n"
    "property double y\n"
    "end_header\n"
).encode()
body = b""
for quad, _ in QUADS:
    body += struct.pack("<BB4I", 9, 4, *quad)
for x, y, z in V:
    body += struct.pack("<fddd", 0.5, z, x, y)
with open("cube_binary.ply", "wb") as f:
    f.write(ply_header + body)
