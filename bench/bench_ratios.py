#!/usr/bin/python3
"""Medians over several `atracer bench` runs, for notes and docs/results tables.

Each DIR holds one run's bench-quick.json (or bench.json). On a shared
machine one run's ratio moves by 10% or more from run to run, so the notes
report the median over a few runs back to back, and the spread.

usage: bench/bench_ratios.py [--structure bvh8] [--table rays|3.5|build|refit] DIR [DIR ...]
  rays (default): the structure's ratio to the run's baseline (ratio_vs_baseline,
        Embree unless --vs) in the ray columns, per scene and thread count;
        cells below 1.0 marked, the count of them last; in brackets each
        cell's lowest and highest run.
  3.5:   table 3.5's render ms after a rebuild (one thread), the structure's
         over --over's (default sbvh), per run and their median.
  build: build_threads_ms at 1 and 2 threads, each with its ratio to the
         baseline at the same thread count, and the 2-over-1 speed-up.
  refit: refit Mtris/s at one thread (triangles over refit_ms).
e.g.   bench/bench_ratios.py /tmp/bq1 /tmp/bq2 /tmp/bq3
       bench/bench_ratios.py --structure sbih2 --table 3.5 /tmp/bq1 /tmp/bq2 /tmp/bq3
"""
import argparse
import collections
import json
import os
import statistics
import sys

RAY_COLUMNS = ["primary_mrays", "shadow_mrays", "ao_mrays", "diffuse_mrays", "packet_mrays", "packet_shadow_mrays"]


def load(run_dir):
    for name in ("bench-quick.json", "bench.json"):
        path = os.path.join(run_dir, name)
        if os.path.exists(path):
            with open(path, encoding="utf-8") as f:
                return json.load(f)
    sys.exit(f"bench_ratios: no bench-quick.json or bench.json in {run_dir}")


def scene_order(runs):
    return list(dict.fromkeys(m["scene"] for run in runs for m in run["measurements"]))


def rays(runs, structure):
    cells = collections.defaultdict(list)
    for run in runs:
        for m in run["measurements"]:
            if m["structure"] == structure and m["experiment"] in RAY_COLUMNS and m.get("ratio_vs_baseline"):
                cells[(m["scene"], m["threads"], m["experiment"])].append(m["ratio_vs_baseline"])
    print("| scene | threads | " + " | ".join(c.replace("_mrays", "") for c in RAY_COLUMNS) + " |")
    print("|---" * (len(RAY_COLUMNS) + 2) + "|")
    below = total = 0
    for scene in scene_order(runs):
        for threads in sorted({k[1] for k in cells if k[0] == scene}):
            row = []
            for c in RAY_COLUMNS:
                v = cells.get((scene, threads, c))
                if not v:
                    row.append("–")
                    continue
                med = statistics.median(v)
                total += 1
                below += med < 1.0
                text = f"{med:.2f}x" if med < 1.0 else f"**{med:.2f}x**"
                row.append(text + (f" ({min(v):.2f}-{max(v):.2f})" if len(v) > 1 else ""))
            print(f"| {scene} | {threads} | " + " | ".join(row) + " |")
    print(f"\n{below} of {total} cells below 1.0x (medians of {len(runs)} run(s))")


def table_35(runs, structure, over):
    print("| scene | " + " | ".join(f"run {i + 1}" for i in range(len(runs))) + " | median |")
    print("|---" * (len(runs) + 2) + "|")
    for scene in scene_order(runs):
        per_run = []
        for run in runs:
            g = {m["structure"]: m["median"] for m in run["measurements"]
                 if m["experiment"] == "render_rebuild_ms" and m["scene"] == scene and m["threads"] == 1}
            if g.get(structure) and g.get(over):
                per_run.append(g[structure] / g[over])
        if per_run:
            print(f"| {scene} | " + " | ".join(f"{r:.2f}" for r in per_run) + f" | {statistics.median(per_run):.2f} |")


def medians(runs, experiment):
    v = collections.defaultdict(list)
    for run in runs:
        for m in run["measurements"]:
            if m["experiment"] == experiment and m["median"] is not None:
                v[(m["scene"], m["structure"], m["threads"])].append(m["median"])
    return {k: statistics.median(x) for k, x in v.items()}


def build(runs, baseline):
    med = medians(runs, "build_threads_ms")
    structures = list(dict.fromkeys(k[1] for k in med))
    print("| scene | " + " | ".join(structures) + " |")
    print("|---" * (len(structures) + 1) + "|")
    for scene in scene_order(runs):
        cells = []
        for s in structures:
            one, two = med.get((scene, s, 1)), med.get((scene, s, 2))
            b1, b2 = med.get((scene, baseline, 1)), med.get((scene, baseline, 2))
            if not (one and two):
                cells.append("–")
            elif s == baseline or not (b1 and b2):
                cells.append(f"{one:.2f} / {two:.2f}; {one / two:.2f}x")
            else:
                cells.append(f"{one:.2f} ({b1 / one:.2f}x) / {two:.2f} ({b2 / two:.2f}x); {one / two:.2f}x")
        print(f"| {scene} | " + " | ".join(cells) + " |")
    print("\nms at 1 thread (ratio to the baseline) / ms at 2 threads (ratio); 2-thread speed-up")


def refit(runs):
    med = medians(runs, "refit_ms")
    triangles = {s["name"]: s["triangles"] for run in runs for s in run["scenes"]}
    structures = list(dict.fromkeys(k[1] for k in med if k[2] == 1))
    print("| scene | " + " | ".join(structures) + " |")
    print("|---" * (len(structures) + 1) + "|")
    for scene in scene_order(runs):
        cells = [f"{triangles[scene] / med[(scene, s, 1)] / 1000:.0f}" if med.get((scene, s, 1)) else "–" for s in structures]
        print(f"| {scene} | " + " | ".join(cells) + " |")
    print("\nrefit Mtris/s at one thread")


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--structure", default="bvh8")
    p.add_argument("--table", default="rays", choices=["rays", "3.5", "build", "refit"])
    p.add_argument("--over", default="sbvh", help="table 3.5's denominator")
    p.add_argument("--vs", default="embree", help="the baseline of the build table")
    p.add_argument("dirs", nargs="+")
    a = p.parse_args()
    runs = [load(d) for d in a.dirs]
    if a.table == "rays":
        rays(runs, a.structure)
    elif a.table == "3.5":
        table_35(runs, a.structure, a.over)
    elif a.table == "build":
        build(runs, a.vs)
    else:
        refit(runs)


if __name__ == "__main__":
    main()
