#!/bin/bash
# The cost of the miss recorder (runtime/src/miss) on the real-time graph: alternated
# launches of configs/paper.toml, ROUNDS rounds of DURATION s each, the order of the
# variants rotated every round:
#   off      graph.miss_context = false
#   default  nothing set (the recorder's /proc samples, no trace)
#   trace    graph.miss_trace = true (the samples and the sched_switch trace)
#   base     only with BASE_FLOTILLA: that build with graph.miss_context = true and
#            graph.miss_trace = false (e.g. main before the cheap sampler: its samples only)
# Prints per launch the 1-minute load average, the tasks' jitter (median over tasks of p50
# and p99), their CPU per cycle, the misses, the misses' causes and the launcher's CPU time
# (user + sys of the launcher and its waited-for children, /usr/bin/time), then per variant
# the median and range of each figure, over all its launches and (marked *) over those
# with no foreign SCHED_FIFO process midway (another engineer's graph on the machine).
#
# usage: bash bench/scripts/ab-miss.sh [ROUNDS] [DURATION] [FLOTILLA] [BASE_FLOTILLA]
#        (VARIANTS="off default" bash bench/scripts/ab-miss.sh ... runs only those)
set -euo pipefail
rounds=${1:-2}
dur=${2:-8}
bin=$(realpath "${3:-target/release/flotilla}")
base=${4:-}
src=$(realpath configs/paper.toml)
d=$(mktemp -d)
trap 'rm -rf "$d"' EXIT
variants="off default trace"
[ -n "$base" ] && variants="$variants base" && base=$(realpath "$base")
variants=${VARIANTS:-$variants}
for v in $variants; do
  case $v in
    off) extra="miss_context = false" ;;
    default) extra="" ;;
    trace) extra="miss_trace = true" ;;
    base) extra=$'miss_context = true\nmiss_trace = false' ;;
  esac
  python3 - "$src" "$d/$v.toml" "$extra" <<'PY'
import sys
s = open(sys.argv[1]).read()
i = s.index('[graph]\n') + len('[graph]\n')
open(sys.argv[2], 'w').write(s[:i] + sys.argv[3] + '\n' + s[i:])
PY
done
read -r -a vs <<<"$variants"
n=${#vs[@]}
for r in $(seq "$rounds"); do
  for i in $(seq 0 $((n - 1))); do
    v=${vs[$(((i + r - 1) % n))]}
    b=$bin
    [ "$v" = base ] && b=$base
    load=$(cut -d' ' -f1 /proc/loadavg)
    # Foreign real-time processes (another graph on the machine; kernel threads left out)
    # midway through the launch.
    (sleep $((dur / 2 + 3)); ps -eo cls=,args= | awk '$1 == "FF" && $2 !~ /^\[/' | grep -vc "$d" >"$d/ff" || true) &
    /usr/bin/time -o "$d/time" -f "%U %S" "$b" launch --config "$d/$v.toml" --duration "$dur" --out "$d/run-$v-$r" >/dev/null 2>&1 || true
    wait
    python3 - "$d/run-$v-$r/report.json" "$v" "$r" "$(cat "$d/time" | tail -1)" "$load" "$d/rows" "$(cat "$d/ff")" <<'PY'
import json, statistics as st, sys
r = json.load(open(sys.argv[1]))
ts = [t for t in r['tasks'] if 'jitter_ns' in t]
p50 = st.median(t['jitter_ns']['p50'] for t in ts) / 1e3
p99 = st.median(t['jitter_ns']['p99'] for t in ts) / 1e3
cyc = sum(t['cycles'] for t in ts)
cpu = sum(t.get('cpu_ns') or 0 for t in ts) / cyc / 1e3
u, s = map(float, sys.argv[4].split())
m = r.get('misses')
causes = {k: v for k, v in (m or {}).get('causes', {}).items() if v} if m else None
miss = r['deadline_misses_total']
print(f"{sys.argv[2]:7} round {sys.argv[3]} (load {sys.argv[5]}, foreign FIFO {sys.argv[7]}): jitter p50 {p50:.1f} us, p99 {p99:.1f} us (medians over tasks); "
      f"task CPU {cpu:.2f} us/cycle; misses {miss} of {r['cycles_total']}; launcher CPU {u + s:.2f} s; causes {causes}", flush=True)
open(sys.argv[6], 'a').write(json.dumps([sys.argv[2], p99, cpu, miss, u + s, float(sys.argv[5]), int(sys.argv[7])]) + '\n')
PY
  done
done
python3 - "$d/rows" "$variants" <<'PY'
import json, statistics as st, sys
rows = [json.loads(l) for l in open(sys.argv[1])]
for v, x in [(v, [r for r in rows if r[0] == v]) for v in sys.argv[2].split()] + [
        (v + '*', [r for r in rows if r[0] == v and r[6] == 0]) for v in sys.argv[2].split()]:
    if not x:
        continue
    def f(i, fmt):
        vals = [r[i] for r in x]
        return f"median {fmt.format(st.median(vals))} ({fmt.format(min(vals))}-{fmt.format(max(vals))})"
    print(f"{v:7}: p99 jitter {f(1, '{:.1f}')} us; task CPU {f(2, '{:.2f}')} us/cycle; "
          f"misses {f(3, '{:.0f}')}; launcher CPU {f(4, '{:.2f}')} s; load {f(5, '{:.2f}')}; {len(x)} launches")
PY
