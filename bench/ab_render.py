#!/usr/bin/python3
"""A/B of two (or more) atracer binaries on whole renders, on a shared, noisy machine.

Runs `BIN [atracer args] -q -statsFile F` for each binary in turn, ROUNDS
times (the order reversed every other round, so neither binary always goes
first), and prints per binary the summed render ms and update ms of each
round (the stats file's render_ms and update_ms columns over every frame),
their medians, and each binary's speed-up over the first (old/new, above 1:
faster). It measured this project's renderer changes (docs/results/bvh8.md:
the any-hit ray without a copy, ambient_occlusion's grouped draws).

usage: bench/ab_render.py ROUNDS BIN_OLD BIN_NEW [BIN ...] -- atracer args
e.g.   bench/ab_render.py 5 /tmp/atracer_old build/release/atracer -- \\
           -scn kitchen --structure bvh8 -fpb auto --render ao --ao-samples 4 \\
           -res 512x512 --frames 0:9 -th 1
"""
import csv
import os
import statistics
import subprocess
import sys
import tempfile


def summed(stats_path):
    """(render ms, update ms) summed over the stats file's frames."""
    render = update = 0.0
    with open(stats_path, newline="") as f:
        for row in csv.DictReader(f):
            render += float(row["render_ms"])
            update += float(row["update_ms"])
    return render, update


def main():
    argv = sys.argv[1:]
    if "--" not in argv or len(argv) < 4:
        sys.exit(__doc__)
    cut = argv.index("--")
    head, args = argv[:cut], argv[cut + 1:]
    try:
        rounds = int(head[0])
    except ValueError:
        sys.exit("ab_render: ROUNDS must be a number, got " + repr(head[0]))
    binaries = head[1:]
    if rounds < 1 or len(binaries) < 2:
        sys.exit("ab_render: give at least one round and two binaries")
    results = {b: [] for b in binaries}
    with tempfile.TemporaryDirectory() as tmp:
        stats = os.path.join(tmp, "stats.csv")
        for r in range(rounds):
            order = binaries if r % 2 == 0 else list(reversed(binaries))
            for b in order:
                cmd = [b] + args + ["-q", "-statsFile", stats]
                done = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
                if done.returncode != 0:
                    sys.exit("ab_render: %s failed (%d): %s" % (" ".join(cmd), done.returncode, done.stderr.strip()))
                results[b].append(summed(stats))
            print("ab_render: round %d of %d done" % (r + 1, rounds), file=sys.stderr)
    base_render = statistics.median(x[0] for x in results[binaries[0]])
    base_total = statistics.median(x[0] + x[1] for x in results[binaries[0]])
    print("| binary | render ms per round | median render ms | speed-up | median update + render ms | speed-up |")
    print("|---|---|---|---|---|---|")
    for b in binaries:
        render = statistics.median(x[0] for x in results[b])
        total = statistics.median(x[0] + x[1] for x in results[b])
        print("| %s | %s | %.1f | %.3fx | %.1f | %.3fx |" % (
            b, " ".join("%.1f" % x[0] for x in results[b]), render, base_render / render, total, base_total / total))
    print("\nmedian of %d alternating rounds of: atracer %s" % (rounds, " ".join(args)))


if __name__ == "__main__":
    main()
