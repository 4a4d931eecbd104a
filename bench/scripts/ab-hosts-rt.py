"""The seven hosts in real time, alternated between builds: ROUNDS rounds of
`launch --hosts configs/paper-hosts.toml --duration DURATION_S` (network namespaces, Zenoh;
root), each round running every FLOTILLA executable once, the order reversed every other
round. Prints one line per run: the outcome, the plant's true max |z|/bound and fail-safe
engagements, the sea bridge's cycles and doorbell passes (a build before the doorbell has
none), the blocks all bridges sent and missed (their rings overflowed), and the commands'
forward latency at the sea
(median of the five edges' p50, largest p99, in ms), with the 1-minute load average.

Usage: sudo python3 bench/scripts/ab-hosts-rt.py ROUNDS DURATION_S FLOTILLA [FLOTILLA...]
"""
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile

rounds = int(sys.argv[1])
duration = sys.argv[2]
exes = sys.argv[3:]
held = {e: 0 for e in exes}
for r in range(rounds):
    for exe in exes if r % 2 == 0 else exes[::-1]:
        d = tempfile.mkdtemp(prefix="ab-hosts-rt")
        load = os.getloadavg()[0]
        p = subprocess.run([exe, "launch", "--hosts", "configs/paper-hosts.toml",
                            "--duration", duration, "--out", d],
                           capture_output=True, text=True)
        try:
            rep = json.load(open(d + "/report.json"))
            sea = next(h for h in rep["hosts"] if h["name"] == "sea")["bridge"]
            plant = next(t for t in rep["tasks"] if t["name"] == "plant")["extras"]
            cmd = [e["latency"] for e in sea["edges"] if e["topic"].startswith("command/")]
            p50 = statistics.median(c["p50"] for c in cmd) / 1e6
            p99 = max(c["p99"] for c in cmd) / 1e6
            bridges = [h["bridge"] for h in rep["hosts"]]
            missed = sum(e["missed"] for b in bridges for e in b["edges"])
            sent = sum(e["forwarded"] for b in bridges for e in b["edges"]
                       if e["direction"] == "send")
            held[exe] += rep["outcome"] == "completed"
            print(f"round {r} {exe}: {rep['outcome'][:48]}, ratio "
                  f"{plant['true_constraint_ratio']:.3f}, fail-safe "
                  f"{plant['failsafe_engagements']}, sea bridge cycles {sea['cycles']} "
                  f"doorbells {sea.get('doorbells', 0)}, all bridges sent {sent} missed {missed}, "
                  f"commands p50 {p50:.2f} ms p99 {p99:.2f} ms, load {load:.1f}", flush=True)
        except (OSError, KeyError, ValueError, StopIteration, TypeError) as x:
            print(f"round {r} {exe}: no report ({x}): {p.stderr[-400:]}", flush=True)
        finally:
            shutil.rmtree(d, ignore_errors=True)
for e in exes:
    print(f"{e}: barrier held in {held[e]} of {rounds} runs")
