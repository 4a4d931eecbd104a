"""Lockstep loop time of several builds, alternated: ROUNDS rounds of
`flotilla launch --mode lockstep` (the paper's 20 s) per build, the order reversed every
other round; prints the median `loop_s` of each build and its per-round ratio to the
first build.

Usage: python3 bench/scripts/ab-lockstep.py ROUNDS FLOTILLA_A FLOTILLA_B [...]
"""
import json
import shutil
import statistics
import subprocess
import sys
import tempfile

rounds = int(sys.argv[1])
bins = sys.argv[2:]
res = {b: [] for b in bins}
for r in range(rounds):
    for b in (bins if r % 2 == 0 else bins[::-1]):
        d = tempfile.mkdtemp(prefix="ab-lockstep")
        p = subprocess.run([b, "launch", "--mode", "lockstep", "--out", d],
                           capture_output=True, text=True)
        try:
            res[b].append(json.load(open(d + "/report.json"))["loop_s"])
        except (OSError, KeyError, ValueError):
            sys.exit(f"{b}: no loop_s in the report: {p.stderr[-500:]}")
        finally:
            shutil.rmtree(d, ignore_errors=True)
base = res[bins[0]]
for b in bins:
    ratios = [x / y for x, y in zip(res[b], base)]
    print(f"{b}: median loop_s {statistics.median(res[b]):.3f} s, "
          f"ratio to the first {statistics.median(ratios):.3f} "
          f"(rounds {', '.join(f'{x:.2f}' for x in ratios)})")
