#!/usr/bin/python3
"""A/B of two (or more) structures_bench binaries on a shared, noisy machine.

Runs the binaries in turn, ROUNDS times (old, new, old, new, ...), each with
the same structures_bench arguments, and prints per (scene, structure) the
median of every timed column over the rounds and each binary's speed-up over
the first (above 1: faster; ms columns are old/new, Mrays/s columns new/old).
Alternating whole runs is what made these figures usable on the 2-core VMs:
a single pair of runs moved the same code by up to 0.4x there.

usage: bench/ab_structures.py ROUNDS BIN_OLD BIN_NEW [BIN ...] -- [structures_bench args]
e.g.   bench/ab_structures.py 7 /tmp/sb_old build/release/structures_bench -- \\
           --scenes exploding-dragon,kitchen --structures sbvh,bvh8 --res 16 --reps 41 --threads 1
Columns: build, refit, refit after load (ms), primary, shadow, ao, diffuse,
packet, packet_shadow (Mrays/s);
--columns build,primary picks some; --best gives each binary's fastest round
instead of the median. Counted columns (nodes/ray, tris/ray,
bytes/tri) are printed once per binary when they differ between binaries.
"""
import argparse
import collections
import statistics
import subprocess
import sys

TIMED = {  # name: (table column, larger is faster)
    "build": (2, False),
    "refit": (3, False),
    "refit_after_load": (4, False),
    "primary": (5, True),
    "shadow": (6, True),
    "ao": (10, True),
    "diffuse": (11, True),
    "packet": (12, True),
    "packet_shadow": (13, True),
}
COUNTED = {"nodes/ray": 7, "tris/ray": 8, "bytes/tri": 9}


def rows(output):
    """(scene, structure) -> table cells of one structures_bench run."""
    out = {}
    for line in output.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) < 14 or cells[0] in ("scene", "---"):
            continue
        out[(cells[0], cells[1])] = cells
    return out


def number(cell):
    try:
        return float(cell)
    except ValueError:
        return None  # "rebuild": the structure cannot refit


def main():
    argv = sys.argv[1:]
    bench_args = []
    if "--" in argv:
        i = argv.index("--")
        argv, bench_args = argv[:i], argv[i + 1:]
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("rounds", type=int)
    ap.add_argument("binaries", nargs="+")
    ap.add_argument("--columns", default=",".join(TIMED))
    ap.add_argument("--best", action="store_true",
                    help="each binary's best round (fastest) instead of the median: on a machine that other "
                         "work slows now and then, the figure that interference disturbs least")
    a = ap.parse_args(argv)
    if len(a.binaries) < 2:
        ap.error("give at least two binaries")
    columns = a.columns.split(",")
    for c in columns:
        if c not in TIMED:
            ap.error(f"unknown column {c!r} (have {', '.join(TIMED)})")
    runs = collections.defaultdict(list)  # binary index -> list of rows()
    for r in range(a.rounds):
        for b, binary in enumerate(a.binaries):
            p = subprocess.run([binary] + bench_args, capture_output=True, text=True)
            if p.returncode != 0:
                sys.exit(f"ab_structures: {binary} failed (exit {p.returncode}):\n{p.stderr[-2000:]}")
            runs[b].append(rows(p.stdout))
        print(f"ab_structures: round {r + 1} of {a.rounds} done", file=sys.stderr)
    keys = sorted(set().union(*(set(t) for t in runs[0])))
    stat = "best" if a.best else "median"
    header = ["scene", "structure"] + [f"{c} ({stat}; speed-up over {a.binaries[0]})" for c in columns]
    print("| " + " | ".join(header) + " |")
    print("|" + "---|" * len(header))
    for key in keys:
        cells = list(key)
        for c in columns:
            col, larger_faster = TIMED[c]
            med = []
            for b in range(len(a.binaries)):
                vals = [number(t[key][col]) for t in runs[b] if key in t]
                vals = [v for v in vals if v is not None]
                best = max if larger_faster else min
                med.append((best(vals) if a.best else statistics.median(vals)) if vals else None)
            if med[0] is None or any(m is None for m in med):
                cells.append("-")
                continue
            parts = [f"{med[0]:.3g}"]
            for m in med[1:]:
                ratio = (m / med[0] if larger_faster else med[0] / m) if m and med[0] else float("nan")
                parts.append(f"{m:.3g} ({ratio:.2f}x)")
            cells.append(" → ".join(parts))
        print("| " + " | ".join(cells) + " |")
        counted = [tuple(runs[b][0][key][i] for i in COUNTED.values()) if key in runs[b][0] else None
                   for b in range(len(a.binaries))]
        if len(set(counted)) > 1:
            print(f"  ({key[0]} {key[1]}: {', '.join(COUNTED)} differ: "
                  + "; ".join(f"{a.binaries[b]} {'/'.join(counted[b] or ())}" for b in range(len(a.binaries))) + ")")
    print(f"\n{stat} of {a.rounds} alternating rounds of: structures_bench {' '.join(bench_args)}")


if __name__ == "__main__":
    main()
