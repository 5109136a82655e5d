#!/usr/bin/python3
"""Whole-animation time of several `atracer render` runs, side by side.

Runs each labelled command ROUNDS times in turn (a, b, c, a, b, c, ...), each
with `-statsFile`, and prints per label the medians over the rounds of the
summed update_ms, the summed render_ms and their total, in seconds, and each
label's total over the first label's (above 1: slower).

usage: bench/whole_animation.py ROUNDS ATRACER 'LABEL|ARGS' ['LABEL|ARGS' ...]
e.g.   bench/whole_animation.py 3 build/release/atracer \\
           'two-level bvh8|--catalog /tmp/m.json -scn marbles2000 --structure bvh8 -res 256x256 -th 1' \\
           'flattened bvh8|--catalog /tmp/m.json -scn marbles2000 --structure bvh8 -res 256x256 -th 1 --flatten -fpb auto'
"""
import csv
import os
import statistics
import subprocess
import sys
import tempfile


def main():
    if len(sys.argv) < 4:
        sys.exit(__doc__)
    rounds, binary = int(sys.argv[1]), os.path.abspath(sys.argv[2])
    runs = [a.split("|", 1) for a in sys.argv[3:]]
    totals = {label: [] for label, _ in runs}
    with tempfile.TemporaryDirectory() as tmp:
        stats = os.path.join(tmp, "stats.csv")
        for r in range(rounds):
            for label, args in runs:
                subprocess.run([binary, "render", "-statsFile", stats] + args.split(), cwd=tmp, check=True,
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
                with open(stats, newline="") as f:
                    rows = list(csv.DictReader(f))
                u = sum(float(x["update_ms"]) for x in rows) / 1000
                rr = sum(float(x["render_ms"]) for x in rows) / 1000
                totals[label].append((u, rr, u + rr))
            print(f"whole_animation: round {r + 1} of {rounds} done", file=sys.stderr)
    print("| run | update s | render s | total s | total over the first run's |")
    print("|---|---|---|---|---|")
    first = None
    for label, _ in runs:
        med = [statistics.median(x[k] for x in totals[label]) for k in range(3)]
        first = first or med[2]
        print(f"| {label} | {med[0]:.3f} | {med[1]:.3f} | {med[2]:.3f} | {med[2] / first:.2f}x |")
    print(f"\nmedians of {rounds} alternating rounds")


if __name__ == "__main__":
    main()
