"""Whole-command wall time of several builds, alternated: ROUNDS rounds of one command
per build (the order reversed every other round), each into a fresh folder removed after;
prints each build's median and range of wall time, its median ratio to the first build
and, for the paper's 20 s, how many times faster than real time it ran. For a lockstep
launch it also prints the median `loop_s` of the report (the loop alone).

Usage: python3 bench/scripts/ab-whole.py [--cold-cache] ROUNDS sim|lockstep FLOTILLA_A [FLOTILLA_B ...]

A lockstep launch takes its timing-budget tolerances from the cache once a build has
searched the configuration (docs/report-format.md, "Timing margins"); `--cold-cache`
gives every run an empty cache folder of its own (`FLOTILLA_CACHE`), so each searches.
Without it the runs use the user's cache, and the script prints how many took the
tolerances from there.

What it times is `FLOTILLA sim --out DIR` or `FLOTILLA launch --mode lockstep --out DIR`
with every file and plot written (the same as
`hyperfine -N "sh -c 'd=$(mktemp -d); FLOTILLA sim --out $d; rm -rf $d'"`, alternated).
"""
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

argv = sys.argv[1:]
cold = bool(argv) and argv[0] == "--cold-cache"
if cold:
    argv = argv[1:]
if len(argv) < 3:
    sys.exit(__doc__)
rounds = int(argv[0])
what = argv[1]
bins = argv[2:]
if what not in ("sim", "lockstep") or not bins:
    sys.exit(__doc__)
args = ["sim"] if what == "sim" else ["launch", "--mode", "lockstep"]
wall = {b: [] for b in bins}
loop = {b: [] for b in bins}
cached = {b: 0 for b in bins}
for r in range(rounds):
    for b in (bins if r % 2 == 0 else bins[::-1]):
        d = tempfile.mkdtemp(prefix="ab-whole")
        env = dict(os.environ)
        if cold:
            env["FLOTILLA_CACHE"] = tempfile.mkdtemp(prefix="ab-whole-cache")
        t0 = time.monotonic()
        p = subprocess.run([b, *args, "--out", d], capture_output=True, text=True, env=env)
        wall[b].append(time.monotonic() - t0)
        if cold:
            shutil.rmtree(env["FLOTILLA_CACHE"], ignore_errors=True)
        if p.returncode != 0:
            sys.exit(f"{b}: exit {p.returncode}: {p.stderr[-500:]}")
        if what == "lockstep":
            try:
                r = json.load(open(d + "/report.json"))
                loop[b].append(r["loop_s"])
            except (OSError, KeyError, ValueError):
                sys.exit(f"{b}: no loop_s in the report")
            t = (r.get("margins") or {}).get("tolerances") or {}
            cached[b] += bool(t.get("from_cache"))
        shutil.rmtree(d, ignore_errors=True)
base = wall[bins[0]]
for b in bins:
    w = wall[b]
    ratios = [x / y for x, y in zip(w, base)]
    line = (f"{b}: wall median {statistics.median(w):.3f} s (min {min(w):.3f}, max {max(w):.3f}),"
            f" {20.0 / statistics.median(w):.0f}x real time for 20 s,"
            f" / first build {statistics.median(ratios):.3f}")
    if loop[b]:
        line += f"; loop_s median {statistics.median(loop[b]):.3f} s"
        line += f"; budget from the cache in {cached[b]} of {len(loop[b])}"
    print(line)
