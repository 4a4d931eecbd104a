"""Lockstep across hosts against one host, alternated: ROUNDS rounds of the fleet's
deployment shape (`configs/paper-vessels.toml`) in lockstep, once on the seven hosts of
`configs/paper-hosts.toml` (network namespaces, Zenoh; root) and once on one host, the
order reversed every other round. Prints, per variant, the median of the plant's loop
time (`tasks/plant.json` `loop_s`: its first release to its last) and of the whole
command's wall time, and the medians of the per-round ratios seven hosts / one host.
Checks that every round's digests agree.

Usage: python3 bench/scripts/ab-hosts-lockstep.py ROUNDS DURATION_S [FLOTILLA]
"""
import json
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

rounds = int(sys.argv[1])
duration = sys.argv[2]
exe = sys.argv[3] if len(sys.argv) > 3 else "target/release/flotilla"
variants = {
    "7 hosts": ["launch", "--hosts", "configs/paper-hosts.toml"],
    "1 host": ["launch", "--config", "configs/paper-vessels.toml"],
}
res = {v: {"loop": [], "wall": []} for v in variants}
for r in range(rounds):
    names = list(variants) if r % 2 == 0 else list(variants)[::-1]
    digests = {}
    for v in names:
        d = tempfile.mkdtemp(prefix="ab-hosts")
        t0 = time.monotonic()
        p = subprocess.run([exe, *variants[v], "--mode", "lockstep", "--duration", duration,
                            "--out", d], capture_output=True, text=True)
        wall = time.monotonic() - t0
        try:
            plant = d + ("/hosts/sea" if v == "7 hosts" else "") + "/tasks/plant.json"
            res[v]["loop"].append(json.load(open(plant))["loop_s"])
            res[v]["wall"].append(wall)
            digests[v] = json.load(open(d + "/report.json"))["output_digest"]
        except (OSError, KeyError, ValueError):
            sys.exit(f"{v}: no result: {p.stderr[-800:]}")
        finally:
            shutil.rmtree(d, ignore_errors=True)
    if len(set(digests.values())) != 1:
        sys.exit(f"round {r}: the digests differ: {digests}")
for what in ("loop", "wall"):
    a, b = res["7 hosts"][what], res["1 host"][what]
    ratios = [x / y for x, y in zip(a, b)]
    print(f"{what}: 7 hosts median {statistics.median(a):.3f} s, 1 host median "
          f"{statistics.median(b):.3f} s, ratio {statistics.median(ratios):.2f} "
          f"(rounds {', '.join(f'{x:.2f}' for x in ratios)})")
