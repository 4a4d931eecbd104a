"""Sensor to actuator with the vessels on their own hosts against the one-host graph,
alternated: ROUNDS rounds of the fleet's deployment shape (`configs/paper-vessels.toml`)
in real time for DURATION_S, once on the seven hosts of `configs/paper-hosts.toml`
(network namespaces, Zenoh; root) and once on one host, the order reversed every other
round.

The path: from the plant's sample (a block header's `sample_ns`, carried through port,
sensor, observer and controller) to the vessel's command being published on the plant's
host. On one host that is the controllers' own latency (`report.json` `latency_ns`, their
sample-to-publication, merged); on seven hosts the sea bridge's `sample_age` of each
`command/<i>` edge (sample to its publication on the sea, after two Zenoh crossings).
Prints per variant the medians over rounds of p50 and p99 (seven hosts: the median of the
five edges' p50 and their largest p99), and the median of the per-round ratios.

Usage: sudo python3 bench/scripts/ab-hosts-latency.py ROUNDS DURATION_S [FLOTILLA]
"""
import json
import shutil
import statistics
import subprocess
import sys
import tempfile

rounds = int(sys.argv[1])
duration = sys.argv[2]
exe = sys.argv[3] if len(sys.argv) > 3 else "target/release/flotilla"
variants = {
    "7 hosts": ["launch", "--hosts", "configs/paper-hosts.toml"],
    "1 host": ["launch", "--config", "configs/paper-vessels.toml"],
}
res = {v: {"p50": [], "p99": []} for v in variants}
for r in range(rounds):
    for v in list(variants) if r % 2 == 0 else list(variants)[::-1]:
        d = tempfile.mkdtemp(prefix="ab-hosts-lat")
        p = subprocess.run([exe, *variants[v], "--duration", duration, "--out", d],
                           capture_output=True, text=True)
        try:
            rep = json.load(open(d + "/report.json"))
            if v == "7 hosts":
                sea = next(h for h in rep["hosts"] if h["name"] == "sea")["bridge"]
                ages = [e["sample_age"] for e in sea["edges"]
                        if e["topic"].startswith("command/")]
                p50 = statistics.median(a["p50"] for a in ages)
                p99 = max(a["p99"] for a in ages)
            else:
                p50, p99 = rep["latency_ns"]["p50"], rep["latency_ns"]["p99"]
            res[v]["p50"].append(p50)
            res[v]["p99"].append(p99)
            print(f"round {r} {v}: {rep['outcome'][:40]}, p50 {p50 / 1e3:.0f} us, "
                  f"p99 {p99 / 1e3:.0f} us", flush=True)
        except (OSError, KeyError, ValueError, StopIteration, TypeError) as x:
            sys.exit(f"{v}: no result ({x}): {p.stderr[-800:]}")
        finally:
            shutil.rmtree(d, ignore_errors=True)
for q in ("p50", "p99"):
    a, b = res["7 hosts"][q], res["1 host"][q]
    ratios = [x / y for x, y in zip(a, b)]
    print(f"{q}: 7 hosts median {statistics.median(a) / 1e3:.0f} us, 1 host median "
          f"{statistics.median(b) / 1e3:.0f} us, ratio {statistics.median(ratios):.2f} "
          f"(rounds {', '.join(f'{x:.2f}' for x in ratios)})")
