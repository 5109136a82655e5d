#!/usr/bin/python3
"""Whole-animation time of each rebuild policy, on a shared, noisy machine.

Runs `BIN [atracer args] -fpb P -q -statsFile F` for every policy P in turn,
ROUNDS times (the order reversed every other round), and prints per policy
the median over the rounds of the animation's whole time (the stats file's
update_ms + render_ms summed over every frame), its update and render parts,
the number of rebuilds, and the ratio of each `auto` policy to the best
fixed period measured in the same rounds (above 1: auto is slower). It is
the measurement of issue 43's bar: `-fpb auto` within 1.1x of the best of
-fpb 1, 2, 4, 8 and 1000.

usage: bench/fpb_policies.py ROUNDS BIN -- atracer args
e.g.   bench/fpb_policies.py 3 build/ci/atracer -- --catalog /tmp/marbles2000.json \\
           -scn marbles2000 --structure bvh -res 256x256 -th 1
Policies: -fpb 1, 2, 4, 8, 1000, `auto` (the default rule) and `auto-threshold`,
`auto-cost` (--rebuild-rule threshold / cost); --policies 1,4,auto picks some.
"""
import argparse
import csv
import os
import statistics
import subprocess
import sys
import tempfile

FIXED = ["1", "2", "4", "8", "1000"]
AUTO = {"auto": [], "auto-threshold": ["--rebuild-rule", "threshold"], "auto-cost": ["--rebuild-rule", "cost"]}


def summed(stats_path):
    """(update ms, render ms, rebuilds) over the stats file's frames."""
    update = render = 0.0
    rebuilds = 0
    with open(stats_path, newline="") as f:
        for row in csv.DictReader(f):
            update += float(row["update_ms"])
            render += float(row["render_ms"])
            rebuilds += row["update"] != "refit"
    return update, render, rebuilds


def policy_args(policy):
    if policy in AUTO:
        return ["-fpb", "auto"] + AUTO[policy]
    return ["-fpb", policy]


def main():
    if "--" not in sys.argv:
        sys.exit(__doc__)
    cut = sys.argv.index("--")
    parser = argparse.ArgumentParser(usage=__doc__)
    parser.add_argument("rounds", type=int)
    parser.add_argument("binary")
    parser.add_argument("--policies", default=",".join(FIXED + ["auto-threshold", "auto-cost"]))
    o = parser.parse_args(sys.argv[1:cut])
    args = sys.argv[cut + 1:]
    policies = o.policies.split(",")
    for p in policies:
        if p not in AUTO and not p.isdigit():
            sys.exit(f"fpb_policies: unknown policy {p!r}")
    runs = {p: [] for p in policies}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(o.rounds):
            order = policies if r % 2 == 0 else list(reversed(policies))
            for p in order:
                stats = os.path.join(tmp, f"stats-{r}-{p}.csv")
                cmd = [o.binary] + args + policy_args(p) + ["-q", "-statsFile", stats]
                done = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
                if done.returncode != 0:
                    sys.exit(f"fpb_policies: {' '.join(cmd)} failed ({done.returncode}): {done.stderr.strip()}")
                runs[p].append(summed(stats))
                u, rd, b = runs[p][-1]
                print(f"round {r + 1}: -fpb {p:15s} whole {u + rd:10.1f} ms (update {u:.1f}, render {rd:.1f}, {b} rebuilds)",
                      file=sys.stderr)
    med = {p: statistics.median(u + rd for u, rd, _ in runs[p]) for p in policies}
    fixed = [p for p in policies if p not in AUTO]
    best = min(fixed, key=lambda p: med[p]) if fixed else None
    print(f"args: {' '.join(args)}; {o.rounds} rounds, medians")
    # Also per round: each policy over that round's best fixed period.
    def per_round(p):
        return statistics.median((runs[p][r][0] + runs[p][r][1]) / min(runs[q][r][0] + runs[q][r][1] for q in fixed)
                                 for r in range(o.rounds))
    print("| policy | whole ms | update ms | render ms | rebuilds | / best fixed | / round's best fixed |")
    print("|---|---|---|---|---|---|---|")
    for p in policies:
        u = statistics.median(x[0] for x in runs[p])
        rd = statistics.median(x[1] for x in runs[p])
        b = statistics.median(x[2] for x in runs[p])
        ratio = f"{med[p] / med[best]:.2f}x | {per_round(p):.2f}x" if best else " | "
        print(f"| -fpb {p}{' (best fixed)' if p == best else ''} | {med[p]:.0f} | {u:.0f} | {rd:.0f} | {b:g} | {ratio} |")


if __name__ == "__main__":
    main()
