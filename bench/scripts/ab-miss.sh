#!/bin/bash
# The cost of the miss recorder (runtime/src/miss) on the real-time graph: alternated
# launches of configs/paper.toml with the recorder off (graph.miss_context = false), with
# its /proc samples only (graph.miss_trace = false) and with samples and the sched_switch
# trace (the default), ROUNDS rounds of DURATION s each; prints per launch the tasks'
# jitter (median over tasks of p50 and p99), their CPU per cycle, the misses, and the
# launcher's own CPU time (user + sys, /usr/bin/time).
#
# usage: bash bench/scripts/ab-miss.sh [ROUNDS] [DURATION] [FLOTILLA]
set -euo pipefail
rounds=${1:-2}
dur=${2:-8}
bin=${3:-target/release/flotilla}
bin=$(realpath "$bin")
src=$(realpath configs/paper.toml)
d=$(mktemp -d)
trap 'rm -rf "$d"' EXIT
for v in off stat on; do
  case $v in
    off) extra="miss_context = false" ;;
    stat) extra="miss_trace = false" ;;
    on) extra="" ;;
  esac
  python3 - "$src" "$d/$v.toml" "$extra" <<'PY'
import sys
s = open(sys.argv[1]).read()
i = s.index('[graph]\n') + len('[graph]\n')
open(sys.argv[2], 'w').write(s[:i] + sys.argv[3] + '\n' + s[i:])
PY
done
for r in $(seq "$rounds"); do
  for v in off stat on; do
    /usr/bin/time -o "$d/time" -f "%U %S" "$bin" launch --config "$d/$v.toml" --duration "$dur" --out "$d/run-$v-$r" >/dev/null 2>&1
    python3 - "$d/run-$v-$r/report.json" "$v" "$r" "$(cat "$d/time")" <<'PY'
import json, statistics as st, sys
r = json.load(open(sys.argv[1]))
ts = [t for t in r['tasks'] if 'jitter_ns' in t]
p50 = st.median(t['jitter_ns']['p50'] for t in ts) / 1e3
p99 = st.median(t['jitter_ns']['p99'] for t in ts) / 1e3
cyc = sum(t['cycles'] for t in ts)
cpu = sum(t.get('cpu_ns') or 0 for t in ts) / cyc / 1e3
u, s = map(float, sys.argv[4].split())
print(f"{sys.argv[2]:4} round {sys.argv[3]}: jitter p50 {p50:.1f} us, p99 {p99:.1f} us (medians over tasks); "
      f"task CPU {cpu:.2f} us/cycle; misses {r['deadline_misses_total']} of {r['cycles_total']}; launcher CPU {u + s:.2f} s")
PY
  done
done
