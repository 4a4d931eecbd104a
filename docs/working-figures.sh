#!/usr/bin/env bash
# Regenerates the figures of docs/paper-interpretation.md that the working set's runs give
# beyond their printed tables: section 6 (velocity maxima), section 10 (t_ix), section 13
# ("Working set, default run": the trajectory figures and the other disturbances).
# Usage: bash docs/working-figures.sh [OUT]   (OUT default /tmp/working-figures; needs
# cargo build --release -p flotilla)
set -euo pipefail
cd "$(dirname "$0")/.."
bin=target/release/flotilla
out=${1:-/tmp/working-figures}
rm -rf "$out" && mkdir -p "$out"

echo "== sim (working set, scenario 4, eq 73)"
"$bin" sim --out "$out/default" | sed -n 2,10p
# t,vessel,x,y,psi,u(6),v(7),r(8),...,z_x(12),z_y(13),z_psi(14),...,tau_u(21),tau_v(22),tau_r(23)
awk -F, 'NR > 1 {
    for (j = 6; j <= 8; j++) { a = $j < 0 ? -$j : $j; if (a > m[j]) m[j] = a }
    if ($1 > 5.0) {
      for (j = 12; j <= 14; j++) { a = $j < 0 ? -$j : $j; if (a > z) z = a }
      sat += ($21 >= 200 || $21 <= -200 || $22 >= 200 || $22 <= -200 || $23 >= 50 || $23 <= -50)
    }
  }
  END { printf "section 6: max abs(u), abs(v), abs(r) = %.2f, %.2f, %.2f\n", m[6], m[7], m[8]
        printf "section 13: after t = 5 s, max abs(z_j) = %.4f m or rad; rows with a command at its limit: %d\n", z, sat }' \
  "$out/default/trajectory.csv"

for d in none eq74; do
  echo "== sim --disturbance $d"
  "$bin" sim --disturbance "$d" --out "$out/$d" | grep -E "fleet"
done
