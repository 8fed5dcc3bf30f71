#!/usr/bin/env python3
"""Episodes per second of one evaluation job with 1 and 2 server replicas sharing a PostgreSQL job
store, beside the same job on one server's SQLite store and `sieve eval` (no store at all), and
the claim latency of a work unit (sieve_job_claim_seconds on /metrics). A benchmark, not a test:
it prints a table and writes JSON.

    python3 tests/server/bench_replicas.py build/sieve [--json out.json] [--rounds 2]

Every configuration serves the shipped model (models/default.ckpt) and runs the same grid
(mw8 x {rapidly, carefully} x 8 episodes at keep 0.5 = 128 episodes); rounds alternate the
configurations so that drift in the machine's speed falls on all of them.
"""
import argparse
import json
import os
import platform
import re
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from pg_fixture import PgCluster  # noqa: E402
from serve_fixture import call, start_server  # noqa: E402

GRID = {"name": "bench", "suite": "mw8", "preferences": ["rapidly", "carefully"], "keep_ratios": [0.5],
        "episodes": 8, "seed": 2000000}
TOTAL = 8 * 2 * 8


def submit_and_wait(base):
    t0 = time.time()
    status, _, body = call(base, "POST", "/v1/evaluations", GRID)
    if status != 202:
        raise SystemExit(f"POST answered {status}: {body[:300]!r}")
    job = json.loads(body)["id"]
    while True:
        status, _, body = call(base, "GET", f"/v1/evaluations/{job}")
        j = json.loads(body)
        if j["status"] in ("done", "failed", "cancelled"):
            break
        time.sleep(0.05)
    dt = time.time() - t0
    if j["status"] != "done" or j["progress"]["done"] != TOTAL:
        raise SystemExit(f"job ended {j['status']}: {j.get('error')}")
    return dt


def claim_stats(base):
    _, _, body = call(base, "GET", "/metrics")
    text = body.decode()
    s = float(re.search(r"^sieve_job_claim_seconds_sum (\S+)$", text, re.M).group(1))
    n = int(re.search(r"^sieve_job_claim_seconds_count (\S+)$", text, re.M).group(1))
    dup = int(re.search(r"^sieve_job_episodes_duplicate_total (\S+)$", text, re.M).group(1))
    return s, n, dup


def run_config(sieve, name, servers, pg):
    procs, bases = [], []
    try:
        for i, (lanes, store) in enumerate(servers):
            args = ["--eval-workers", str(lanes)]
            if store == "pg":
                args += ["--job-store", pg.url(), "--replica", f"{name}-{i}"]
            p, b = start_server(sieve, *args)
            procs.append(p)
            bases.append(b)
        dt = submit_and_wait(bases[0])
        s = n = dup = 0
        for b in bases:
            a, c, d = claim_stats(b)
            s, n, dup = s + a, n + c, dup + d
        return {"seconds": dt, "episodes_per_s": TOTAL / dt, "claims": n,
                "mean_claim_ms": 1e3 * s / n if n else None, "duplicate_episodes": dup}
    finally:
        for p in procs:
            p.terminate()
            p.wait(timeout=60)


def run_eval(sieve, workers):
    t0 = time.time()
    subprocess.run([sieve, "eval", "--model", os.path.join(os.environ.get("SIEVE_HOME", "."), "models/default.ckpt"),
                    "--suite", "mw8", "--preference", "rapidly;carefully", "--keep", "0.5",
                    "--episodes", "8", "--seed", "2000000", "--workers", str(workers)],
                   check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    dt = time.time() - t0
    return {"seconds": dt, "episodes_per_s": TOTAL / dt}


def median(xs):
    xs = sorted(xs)
    return xs[len(xs) // 2] if len(xs) % 2 else (xs[len(xs) // 2 - 1] + xs[len(xs) // 2]) / 2


def summarize(results):
    """Prints and returns the median episodes/s of each configuration and, round by round, its
    ratio to one replica with one lane measured in the same round (the machine's speed drifts
    between rounds; within one they ran back to back)."""
    base = "pg-1-replica-1-lane"
    med = {k: median([x["episodes_per_s"] for x in v]) for k, v in results.items()}
    ratios = {k: [x["episodes_per_s"] / b["episodes_per_s"] for x, b in zip(v, results[base])]
              for k, v in results.items()}
    print("\nepisodes/s: median over rounds; ratio to one replica with one lane in the same round")
    for k in results:
        rs = " ".join(f"{r:4.2f}" for r in ratios[k])
        print(f"  {k:28s} {med[k]:6.2f}   ratios {rs}   median {median(ratios[k]):4.2f}x")
    claims = [x["mean_claim_ms"] for k, v in results.items() if k.startswith("pg") for x in v]
    sq = [x["mean_claim_ms"] for k, v in results.items() if k.startswith("sqlite") for x in v]
    print(f"mean claim latency per unit: PostgreSQL {min(claims):.2f} .. {max(claims):.2f} ms, "
          f"SQLite {min(sq):.2f} .. {max(sq):.2f} ms")
    return med, ratios


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("sieve")
    ap.add_argument("--json")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--summarize", help="print the summary of an earlier run's JSON and exit")
    a = ap.parse_args()
    if a.summarize:
        with open(a.summarize) as f:
            summarize(json.load(f)["rounds"])
        return
    configs = [
        ("pg-1-replica-1-lane", [(1, "pg")]),
        ("pg-2-replicas-1-lane-each", [(1, "pg"), (1, "pg")]),
        ("pg-1-replica-2-lanes", [(2, "pg")]),
        ("sqlite-1-server-2-lanes", [(2, "sqlite")]),
    ]
    results = {name: [] for name, _ in configs}
    results["sieve-eval-2-workers"] = []
    with PgCluster() as pg:
        for r in range(a.rounds):
            for name, servers in configs:
                res = run_config(a.sieve, name, servers, pg)
                results[name].append(res)
                print(f"round {r + 1} {name:28s} {res['seconds']:6.2f} s  {res['episodes_per_s']:6.2f} episodes/s  "
                      f"claims {res['claims']}  mean claim {res['mean_claim_ms']:.2f} ms  "
                      f"duplicates {res['duplicate_episodes']}", flush=True)
            res = run_eval(a.sieve, 2)
            results["sieve-eval-2-workers"].append(res)
            print(f"round {r + 1} {'sieve-eval-2-workers':28s} {res['seconds']:6.2f} s  "
                  f"{res['episodes_per_s']:6.2f} episodes/s", flush=True)
    med, ratios = summarize(results)
    out = {"grid": GRID, "episodes": TOTAL, "machine": {"cpus": os.cpu_count(), "platform": platform.platform()},
           "rounds": results, "median_episodes_per_s": med,
           "ratio_to_1_replica_1_lane_per_round": ratios,
           "median_ratio_to_1_replica_1_lane": {k: median(v) for k, v in ratios.items()}}
    if a.json:
        tmp = a.json + ".tmp"
        with open(tmp, "w") as f:
            json.dump(out, f, indent=2)
            f.write("\n")
        os.replace(tmp, a.json)


if __name__ == "__main__":
    main()
