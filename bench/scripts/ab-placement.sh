#!/bin/bash
# The real-time graph at N = 5, a base build against this one, alternated (base, new, new,
# base): `flotilla-bench graph --duration 10 --rounds 1` of each, outputs in OUT.
# Usage: bash bench/scripts/ab-placement.sh <base flotilla> <base flotilla-bench> [OUT]
# (docs/benchmarks-history.md, "Scaling with N at the automatic placement").
set -u
base=$1; base_bench=$2; out=${3:-/tmp/ab-placement}
mkdir -p "$out"
for who in base new new base; do
  f="$out/$who-$(date +%H%M%S).txt"
  if [ "$who" = base ]; then
    FLOTILLA_BIN=$base "$base_bench" graph --duration 10 --rounds 1 > "$f" 2>&1
  else
    FLOTILLA_BIN=target/release/flotilla target/release/flotilla-bench graph --duration 10 --rounds 1 > "$f" 2>&1
  fi
  echo "$who: $f (exit $?)"
done
