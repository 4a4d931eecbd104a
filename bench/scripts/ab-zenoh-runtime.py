"""Zenoh's thread layout against Zenoh's default, alternated: ROUNDS rounds, each running
`flotilla-bench zenoh --count COUNT --round 500 --size 200` once per variant (the order
rotated per round): the ordinary transport (the bridges') and the low-latency one, each
with Zenoh's default layout (`ZENOH_RUNTIME='()'`) and with Flotilla's
(`ZENOH_RUNTIME` unset: the benchmark gives its peers `(acc: (handover: rx))`).
Prints per variant the medians over rounds of Zenoh's p50, UDP's p50 (same run) and of
the per-round ratio Zenoh / UDP. Root is needed (network namespaces).

Usage: sudo python3 bench/scripts/ab-zenoh-runtime.py ROUNDS [COUNT] [FLOTILLA_BENCH]
"""
import os
import statistics
import subprocess
import sys

rounds = int(sys.argv[1])
count = sys.argv[2] if len(sys.argv) > 2 else "1500"
exe = sys.argv[3] if len(sys.argv) > 3 else "target/release/flotilla-bench"
variants = {
    "ordinary, Zenoh's default layout": ([], "()"),
    "ordinary, acceptor handed over to rx": ([], None),
    "low-latency, Zenoh's default layout": (["--lowlatency"], "()"),
    "low-latency, acceptor handed over to rx": (["--lowlatency"], None),
}
res = {v: [] for v in variants}
names = list(variants)
for r in range(rounds):
    for k in range(len(names)):
        v = names[(r + k) % len(names)]
        flags, layout = variants[v]
        env = dict(os.environ)
        env.pop("ZENOH_RUNTIME", None)
        if layout is not None:
            env["ZENOH_RUNTIME"] = layout
        out = subprocess.run([exe, "zenoh", "--count", count, "--round", "500", "--size", "200",
                              *flags], capture_output=True, text=True, env=env).stdout
        p50 = {}
        for line in out.splitlines():
            f = line.split()
            if len(f) >= 3 and f[0] in ("zenoh", "udp") and f[1].isdigit():
                p50[f[0]] = float(f[2])
        if len(p50) == 2:
            res[v].append((p50["zenoh"], p50["udp"]))
            print(f"round {r + 1}: {v}: zenoh {p50['zenoh']:.1f} us, udp {p50['udp']:.1f} us",
                  flush=True)
        else:
            print(f"round {r + 1}: {v}: no result\n{out}", flush=True)
print()
for v in names:
    rows = res[v]
    if not rows:
        print(f"{v}: no result")
        continue
    z = statistics.median(a for a, _ in rows)
    u = statistics.median(b for _, b in rows)
    q = statistics.median(a / b for a, b in rows)
    print(f"{v}: zenoh p50 {z:.1f} us, udp p50 {u:.1f} us, zenoh / udp {q:.2f} "
          f"(median of {len(rows)} rounds)")
