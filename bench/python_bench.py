#!/usr/bin/python3
"""The Python module's costs, each as a ratio to a baseline from the same run
(README "Other benchmarks"; docs/results/python.md):

1. Tracing overhead: Structure.intersect on N rays against the same batch
   through the C++ API in one process (build/api_bench: the binding's own
   cost), and against `atracer query` on the same rays from a binary file (its
   time on N rays minus its time on one ray, i.e. without the scene and
   structure loads; it also reads the rays and writes the hits), for 1 and 2
   threads. All use the same saved structure; the hits must be identical.
2. Loading a saved structure against building it, per structure.

usage: PYTHONPATH=BUILD/python /usr/bin/python3 bench/python_bench.py BUILD/atracer [--scene dragon] [--rays 1000000] [--repeat 5]
(BUILD/api_bench, next to BUILD/atracer, is the C++ baseline.)
"""
import argparse
import os
import statistics
import struct
import subprocess
import sys
import tempfile
import time

import numpy as np

import atracer


def median_time(fn, repeat):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def write_rays(path, o, d):
    n = len(o)
    rec = np.zeros((n, 8), np.float32)
    rec[:, 0:3], rec[:, 3:6], rec[:, 7] = o, d, np.inf
    with open(path, "wb") as f:
        f.write(b"ATRAYS1\0" + struct.pack("<Q", n) + rec.tobytes())


def read_hits(path):
    data = open(path, "rb").read()
    n = struct.unpack("<Q", data[8:16])[0]
    rec = np.frombuffer(data, dtype=np.dtype([("t", "<f4"), ("prim", "<u4"), ("u", "<f4"), ("v", "<f4")]), count=n, offset=16)
    return rec


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("atracer")
    ap.add_argument("--scene", default="dragon")
    ap.add_argument("--rays", type=int, default=1_000_000)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--structure", default="sbvh")
    args = ap.parse_args()
    work = tempfile.mkdtemp(prefix="atracer-python-bench-")
    v, i = atracer.load_scene(args.scene)
    print(f"scene {args.scene}: {len(i)} triangles, {len(v)} vertices; {args.rays} rays; medians of {args.repeat}")

    # Camera-like rays from a sphere around the mesh towards points near its centre.
    rng = np.random.default_rng(1)
    lo, hi = v.min(axis=0), v.max(axis=0)
    c, r = (lo + hi) / 2, float(np.linalg.norm(hi - lo))
    dirs = rng.normal(size=(args.rays, 3))
    o = (c + r * dirs / np.linalg.norm(dirs, axis=1, keepdims=True)).astype(np.float32)
    d = (c + rng.uniform(-0.3, 0.3, (args.rays, 3)) * (hi - lo) - o).astype(np.float32)
    rays_file, one_file = os.path.join(work, "rays.bin"), os.path.join(work, "one.bin")
    write_rays(rays_file, o, d)
    write_rays(one_file, o[:1], d[:1])

    s = atracer.Structure(args.structure, v, i)
    structure_file = os.path.join(work, f"{args.structure}.ats")
    s.save(structure_file)

    api_bench = os.path.join(os.path.dirname(args.atracer), "api_bench")
    print("\n1. tracing: Structure.intersect against the C++ API and atracer query (same rays, same saved structure)")
    print("| threads | Python Structure.intersect (s) | C++ Structure::intersect (s) | Python / C++ | query, N rays minus 1 ray (s) | Python / query |")
    print("|---|---|---|---|---|---|")
    for threads in (1, 2):
        loaded = atracer.Structure.load(structure_file, v, i, threads=threads)
        hits_file = os.path.join(work, "hits.bin")

        def query(path):
            subprocess.run([args.atracer, "query", "-scn", args.scene, "--structure-file", structure_file, "--binary",
                            "--rays", path, "--hits", hits_file, "-th", str(threads)], check=True)

        py, cpp, full, one = [], [], [], []
        for _ in range(args.repeat):  # alternate, so load on the machine hits all alike
            t0 = time.perf_counter(); h = loaded.intersect(o, d); py.append(time.perf_counter() - t0)
            cpp.append(float(subprocess.run([api_bench, args.scene, structure_file, rays_file, str(threads), "3"],
                                            check=True, capture_output=True, text=True).stdout))
            t0 = time.perf_counter(); query(rays_file); full.append(time.perf_counter() - t0)
            t0 = time.perf_counter(); query(one_file); one.append(time.perf_counter() - t0)
        query(rays_file)  # the last run above wrote the one-ray answer
        q = read_hits(hits_file)
        same = np.array_equal(q["t"], h["t"]) and np.array_equal(q["prim"], h["prim"])
        py_t, c_t = statistics.median(py), statistics.median(cpp)
        q_t = statistics.median(full) - statistics.median(one)
        print(f"| {threads} | {py_t:.3f} | {c_t:.3f} | {py_t / c_t:.3f} | {q_t:.3f} | {py_t / q_t:.3f} |" + ("" if same else " HITS DIFFER"))
        if not same:
            sys.exit("the module and query disagree")

    print("\n2. loading a saved structure against building it (from Python, 1 thread)")
    print("| structure | build (ms) | load (ms) | build / load | file (MB) |")
    print("|---|---|---|---|---|")
    for name in [n for n in atracer.structures() if not n.startswith("embree")]:
        path = os.path.join(work, f"{name}.ats")
        atracer.Structure(name, v, i, threads=1).save(path)
        build = median_time(lambda: atracer.Structure(name, v, i, threads=1), args.repeat)
        load = median_time(lambda: atracer.Structure.load(path, v, i, threads=1), args.repeat)
        print(f"| {name} | {1e3 * build:.1f} | {1e3 * load:.1f} | {build / load:.1f} | {os.path.getsize(path) / 1e6:.1f} |")


if __name__ == "__main__":
    main()
