#!/usr/bin/env python3
"""Writes an OBJ frame sequence for timing sequence loads (--stream-frames):
a grid of 2*S*S triangles waving over FRAMES frames, DIR/frame_%03d.obj.

usage: python3 scripts/obj-sequence.py DIR [--side S] [--frames N]
(default S 500: 500,000 triangles, about 20 MB a frame; 8 frames)"""
import argparse
import os

import numpy as np


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("dir")
    p.add_argument("--side", type=int, default=500)
    p.add_argument("--frames", type=int, default=8)
    a = p.parse_args()
    os.makedirs(a.dir, exist_ok=True)
    n = a.side + 1
    x, y = np.meshgrid(np.linspace(-1, 1, n), np.linspace(-1, 1, n))
    i = np.arange(a.side)
    v00 = (i[None, :] + n * i[:, None]).ravel() + 1
    faces = np.stack([v00, v00 + 1, v00 + n + 1, v00, v00 + n + 1, v00 + n], axis=1).reshape(-1, 3)
    face_text = "".join("f %d %d %d\n" % tuple(f) for f in faces)
    for k in range(a.frames):
        z = 0.1 * np.sin(6 * x + 0.5 * k) * np.cos(4 * y)
        verts = np.stack([x.ravel(), y.ravel(), z.ravel()], axis=1)
        with open(os.path.join(a.dir, "frame_%03d.obj" % k), "w") as out:
            out.write("".join("v %.6f %.6f %.6f\n" % tuple(p) for p in verts))
            out.write(face_text)


if __name__ == "__main__":
    main()
