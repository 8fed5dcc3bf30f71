#!/usr/bin/env python3
"""Evaluation jobs survive SIGKILL: start `sieve serve --init-random --data-dir D --port 0`,
submit a grid of 12 episodes (2 tasks x 2 preferences x 3 episodes, one video per cell), wait
until at least 2 episodes are stored, kill the server with SIGKILL, start it again on the same
data directory and wait for the job to finish. The stored episodes must be exactly the grid's
(cell, episode) pairs, none twice, progress.done == total, the episodes finished before the
kill unchanged, and every episode marked with a video must serve a WebM.

    python3 eval_resume_test.py path/to/sieve
"""
import json
import os
import signal
import subprocess
import sys
import tempfile
import time

from serve_fixture import call, start_server, wait_ready

SIEVE = sys.argv[1]
GRID = {
    "name": "resume test",
    "tasks": ["button-press", "drawer-close"],
    "preferences": ["rapidly", "carefully"],
    "keep_ratios": [0.5],
    "episodes": 3,
    "seed": 4242,
    "videos": 1,
}
CELLS, PER_CELL = 4, 3
failures = []


def check(cond, msg):
    if not cond:
        failures.append(msg)
        print("FAIL", msg, flush=True)


def start(data_dir):
    return start_server(SIEVE, "--init-random", "--data-dir", data_dir)


def get_json(base, path):
    status, _, body = call(base, "GET", path)
    if status != 200:
        raise SystemExit(f"FAIL: GET {path} answered {status}: {body[:200]!r}")
    return json.loads(body)


def main():
    tmp = tempfile.mkdtemp(prefix="sieve-resume-")
    data = os.path.join(tmp, "data")
    proc, base = start(data)
    try:
        wait_ready(base)
        status, _, body = call(base, "POST", "/v1/evaluations", GRID)
        check(status == 202, f"POST answered {status}: {body[:200]!r}")
        job = json.loads(body)
        jid = job["id"]
        check(job["progress"]["total"] == CELLS * PER_CELL, "total " + str(job["progress"]["total"]))
        deadline = time.time() + 300  # hang guards only: a loaded 2-core machine needs minutes
        while True:
            j = get_json(base, "/v1/evaluations/" + jid)
            if j["progress"]["done"] >= 2:
                break
            if time.time() > deadline:
                raise SystemExit("FAIL: fewer than 2 episodes after 300 s")
            time.sleep(0.05)
        before = get_json(base, f"/v1/evaluations/{jid}/episodes")["episodes"]
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        print(f"killed with SIGKILL after {len(before)} stored episodes (status was {j['status']})", flush=True)
        check(len(before) < CELLS * PER_CELL, "the job finished before the kill; nothing was resumed")
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()

    proc, base = start(data)
    try:
        wait_ready(base)
        j = get_json(base, "/v1/evaluations/" + jid)
        print(f"after restart: status {j['status']}, {j['progress']['done']}/{j['progress']['total']}", flush=True)
        check(j["status"] in ("queued", "running", "done"), "status after restart " + j["status"])
        check(j["progress"]["done"] >= len(before), "episodes lost in the kill")
        deadline = time.time() + 450
        while j["status"] in ("queued", "running"):
            if time.time() > deadline:
                raise SystemExit("FAIL: the resumed job did not finish in 450 s")
            time.sleep(0.2)
            j = get_json(base, "/v1/evaluations/" + jid)
        check(j["status"] == "done", "final status " + j["status"] + " " + str(j.get("error")))
        check(j["progress"]["done"] == j["progress"]["total"] == CELLS * PER_CELL, "progress " + str(j["progress"]))
        eps = get_json(base, f"/v1/evaluations/{jid}/episodes")["episodes"]
        pairs = [(e["cell"], e["episode"]) for e in eps]
        check(len(pairs) == len(set(pairs)), "an episode is stored twice: " + str(sorted(pairs)))
        check(sorted(set(pairs)) == [(c, k) for c in range(CELLS) for k in range(PER_CELL)],
              "stored episodes are not the grid: " + str(sorted(pairs)))
        check(sum(c["episodes"] for c in j["results"]["cells"]) == CELLS * PER_CELL, "results count")
        now = {(e["cell"], e["episode"]): e for e in eps}
        for e in before:
            a = now.get((e["cell"], e["episode"]))
            check(a is not None and a["returns"] == e["returns"] and a["length"] == e["length"],
                  f"episode {e['n']} changed across the restart")
        videos = [e for e in eps if e["video"]]
        check(len(videos) == CELLS, f"{len(videos)} videos, expected one per cell")
        for e in videos:
            status, ctype, body = call(base, "GET", f"/v1/evaluations/{jid}/episodes/{e['n']}/video")
            check(status == 200 and ctype == "video/webm" and body[:4] == b"\x1a\x45\xdf\xa3" and b"V_VP8" in body,
                  f"video {e['n']}: {status} {ctype} {len(body)} bytes")
        vdir = os.path.join(data, "videos", jid)
        left = [f for f in os.listdir(vdir) if ".tmp." in f]
        check(not left, "temporary video files left behind: " + str(left))
        print(f"resumed: {len(eps)} episodes, {len(videos)} videos", flush=True)
    finally:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
    print("ok" if not failures else f"{len(failures)} failure(s)")
    sys.exit(1 if failures else 0)


main()
