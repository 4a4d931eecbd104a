#!/usr/bin/env bash
# Regenerates every figure of docs/paper-interpretation.md section 13, "Literal set":
# the two --compare tables and the default run of configs/paper-literal.toml, the derived
# trajectory figures, and the table of the two changes that make the literal set settle.
# Usage: bash docs/literal-figures.sh [OUT]   (OUT default /tmp/literal-figures; needs a
# release build: cargo build --release -p flotilla)
set -euo pipefail
cd "$(dirname "$0")/.."
bin=target/release/flotilla
out=${1:-/tmp/literal-figures}
rm -rf "$out" && mkdir -p "$out"
lit=configs/paper-literal.toml

echo "== sim --compare --config $lit (Tables I and II)"
"$bin" sim --compare --config "$lit" --out "$out/compare" | sed -n 1,13p

echo "== sim --config $lit (scenario 4, eq 73), every step recorded"
"$bin" sim --config "$lit" --record-every 1 --out "$out/sim" | grep -E "fleet|barrier" || true
# t,vessel,...,z_x(12),z_y(13),z_psi(14),lo_x(15),hi_x(16),lo_y,hi_y,lo_psi,hi_psi(20),tau_u(21),tau_v,tau_r(23)
awk -F, 'NR > 1 {
    v = $2; hit = 0
    for (j = 0; j < 3; j++) { z = $(12 + j); lo = $(15 + 2 * j); hi = $(16 + 2 * j)
        if (z >= hi || z <= lo) hit = 1 }
    if (hit && !(v in first)) first[v] = $1
  }
  END { mn = 1e9; mx = -1; for (v in first) { if (first[v] < mn) mn = first[v]; if (first[v] > mx) mx = first[v]; n++ }
        printf "vessels whose error reached its bound: %d, first between t = %.3f s and %.3f s\n", n, mn, mx }' \
  "$out/sim/trajectory.csv"
# After t = 5 s, on the rows of every 10th step (t = k * 0.001, k a multiple of 10).
awk -F, 'NR > 1 && $1 > 5.0 {
    k = int($1 * 1000 + 0.5); if (k % 10 != 0) next
    for (j = 12; j <= 14; j++) { a = $j < 0 ? -$j : $j; if (a > zmax) zmax = a }
    sat = ($21 >= 200 || $21 <= -200 || $22 >= 200 || $22 <= -200 || $23 >= 50 || $23 <= -50)
    rows++; s += sat
  }
  END { printf "after t = 5 s: max abs(z) %.2f m or rad; %.1f %% of the rows (every 10th step) with a command axis at its limit\n", zmax, 100 * s / rows }' \
  "$out/sim/trajectory.csv"

echo "== the two changes (Table I, disturbance none: fleet mean IAE / settle / ratio)"
for ch in hgo c3 both; do
  f="$out/literal-$ch.toml"
  cp "$lit" "$f"
  case $ch in hgo|both) sed -i 's/^m = 0.2$/m = 0.01/; s/^m1 = 5.0$/m1 = 2.0/' "$f" ;; esac
  case $ch in c3|both) sed -i 's/^c3 = \[2.0, 2.0, 2.0\]/c3 = [260.0, 340.0, 28.0]/; s/^c4 = \[3.0, 3.0, 3.0\]/c4 = [10.0, 10.0, 1.0]/' "$f" ;; esac
  echo "-- $ch"
  "$bin" sim --compare --config "$f" --out "$out/compare-$ch" | sed -n 3,7p |
    awk 'NR > 1 { printf "scenario %s: %.3f / %s / %.3g\n", $1, $8, ($3 == "never" ? "never" : $3 " s"), $10 }'
done
