#!/usr/bin/env bash
# In-process loop time of several builds, alternated: ROUNDS rounds, each running
# `flotilla-bench inprocess --n 5 --reps 3` of every build once, in an order rotated per
# round; prints the median per build and the median (and quartiles) of the per-round
# ratios of the last build to each other one.
# Usage: bash bench/scripts/ab-inprocess.sh ROUNDS BENCH_A BENCH_B [BENCH_C ...]
# (BENCH_*: flotilla-bench binaries of the builds; the last is the one compared.)
set -euo pipefail
rounds=$1; shift
bins=("$@")
out=$(mktemp)
for r in $(seq 1 "$rounds"); do
  for k in $(seq 0 $((${#bins[@]} - 1))); do
    j=$(( (r + k) % ${#bins[@]} ))
    v=$("${bins[$j]}" inprocess --n 5 --reps 3 2>&1 | awk '$1==5{print $2}')
    echo "$r $j $v" >> "$out"
  done
done
python3 - "$out" "${bins[@]}" <<'PY'
import sys, statistics, collections
rows = collections.defaultdict(dict)
for line in open(sys.argv[1]):
    r, j, v = line.split()
    rows[int(r)][int(j)] = float(v)
bins = sys.argv[2:]
last = len(bins) - 1
q = lambda v: (sorted(v)[len(v) // 4], sorted(v)[(3 * len(v)) // 4])
for j, b in enumerate(bins):
    ms = statistics.median(rows[r][j] for r in rows)
    line = f"{b}: median {ms:.2f} ms"
    if j != last:
        ratios = [rows[r][last] / rows[r][j] for r in rows]
        lo, hi = q(ratios)
        line += f"; last / this {statistics.median(ratios):.3f} (quartiles {lo:.3f}-{hi:.3f})"
    print(line)
PY
rm -f "$out"
