#!/usr/bin/env python3
"""Several `sieve serve` replicas share one PostgreSQL job store (docs/replicas.md). A throw-away
cluster (pg_fixture.py) backs two replicas A and B of the same model (--init-random, one seed,
lease 3 s). The test:

1. submits job 1 to A and job 2 to B; once both replicas have stored episodes of job 1, SIGKILLs
   B mid-unit;
2. waits for both jobs to finish on A, the survivor, and checks in the database: every (job, n)
   of the grid stored exactly once, the episodes of both replicas among them, no lease held,
   both jobs done;
3. runs job 1's grid on a single SQLite server and checks every episode equals the replicas';
4. starts a replica C, submits job 3 to A, cancels it on C once both hold its units, and checks
   that every replica stops (no lease held, no episode stored after);
5. runs deploy/haproxy.cfg in front of A and C: a job submitted and followed through the proxy,
   which keeps answering while C stops;
6. checks that the password is in no log, that a wrong password and a database of a newer
   schema are refused with a message and a non-zero exit.

    python3 replicas_test.py path/to/sieve
"""
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from pg_fixture import PgCluster  # noqa: E402
from serve_fixture import call, start_server  # noqa: E402

SIEVE = sys.argv[1]
ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
GRID1 = {"name": "replicas 1", "tasks": ["button-press", "drawer-close"], "preferences": ["rapidly", "carefully"],
         "keep_ratios": [0.5], "episodes": 6, "seed": 5150}
GRID2 = {"name": "replicas 2", "tasks": ["drawer-close"], "episodes": 5, "seed": 77}
GRID3 = {"name": "replicas 3", "tasks": ["button-press", "drawer-close"], "preferences": ["rapidly", "carefully"],
         "episodes": 12, "seed": 31}
failures = []


def check(cond, msg):
    print(("ok  " if cond else "FAIL") + " " + msg, flush=True)
    if not cond:
        failures.append(msg)


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _status(base, path):
    try:
        return call(base, "GET", path)[0]
    except OSError:
        return None


def get_json(base, path):
    status, _, body = call(base, "GET", path)
    if status != 200:
        raise SystemExit(f"FAIL: GET {path} answered {status}: {body[:200]!r}")
    return json.loads(body)


def submit(base, grid):
    status, _, body = call(base, "POST", "/v1/evaluations", grid)
    if status != 202:
        raise SystemExit(f"FAIL: POST answered {status}: {body[:300]!r}")
    return json.loads(body)["id"]


def wait_for(what, cond, timeout=240):
    deadline = time.time() + timeout
    while time.time() < deadline:
        v = cond()
        if v:
            return v
        time.sleep(0.2)
    raise SystemExit(f"FAIL: timed out waiting for {what}")


def main():
    tmp = tempfile.mkdtemp(prefix="sieve-replicas-")
    logs = {}
    startup = {}  # what each server printed on stdout until it listened
    procs = []

    def replica(name, *extra, pg):
        # A gets the whole connection string through $SIEVE_JOB_STORE, the others the password
        # through libpq's PGPASSWORD: neither puts it on the command line.
        logs[name] = open(os.path.join(tmp, name + ".log"), "w+")
        if name == "A":
            store, env = [], {**os.environ, "SIEVE_JOB_STORE": pg.url()}
        else:
            store, env = ["--job-store", pg.url(password="")], {**os.environ, "PGPASSWORD": pg.password}
        proc, base = start_server(SIEVE, "--init-random", "--init-seed", "3", *store,
                                  "--job-lease-s", "3", "--replica", name, "--eval-workers", "1",
                                  "--data-dir", os.path.join(tmp, name), *extra, stderr=logs[name], env=env)
        with open(f"/proc/{proc.pid}/cmdline", "rb") as f:
            check(pg.password.encode() not in f.read(), f"{name}'s command line does not hold the password")
        procs.append(proc)
        # What it prints on stdout from now on (the start-up lines after "listening"), read
        # on a thread so that the pipe never fills.
        startup[name] = proc.startup

        def drain(out=proc.stdout, lines=proc.startup):
            for line in out:
                lines.append(line)
        threading.Thread(target=drain, daemon=True).start()
        return proc, base

    with PgCluster() as pg:
        try:
            a, base_a = replica("A", pg=pg)
            b, base_b = replica("B", pg=pg)
            j1 = submit(base_a, GRID1)
            j2 = submit(base_b, GRID2)
            total1 = 2 * 2 * 6

            def both_stored():
                rows = pg.sql(f"SELECT replica, count(*) FROM episodes WHERE job = '{j1}' GROUP BY replica")
                got = dict(r.split("|") for r in rows.splitlines() if r)
                held_b = pg.sql(f"SELECT count(*) FROM units WHERE job = '{j1}' AND owner = 'B'")
                return "A" in got and "B" in got and held_b == "1" and got
            got = wait_for("both replicas storing job 1's episodes", both_stored)
            b.send_signal(signal.SIGKILL)
            b.wait()
            killed_at = time.time()
            check(True, f"B killed mid-unit, job 1 had {got} episodes stored")

            def done(base, job):
                j = get_json(base, f"/v1/evaluations/{job}")
                return j["status"] in ("done", "failed", "cancelled") and j
            r1 = wait_for("job 1 on the survivor", lambda: done(base_a, j1))
            r2 = wait_for("job 2 on the survivor", lambda: done(base_a, j2))
            print(f"jobs finished {time.time() - killed_at:.1f} s after the kill", flush=True)
            check(r1["status"] == "done" and r1["progress"]["done"] == total1, f"job 1 done on A: {r1['progress']}")
            check(r2["status"] == "done" and r2["progress"]["done"] == 5, f"job 2 (submitted to B) done on A: "
                  f"{r2['progress']}")
            for job, total in ((j1, total1), (j2, 5)):
                n, distinct, lo, hi = pg.sql(f"SELECT count(*), count(DISTINCT n), min(n), max(n) FROM episodes "
                                             f"WHERE job = '{job}'").split("|")
                check(n == distinct == str(total) and lo == "0" and hi == str(total - 1),
                      f"{job}: {n} episodes stored, {distinct} distinct, n {lo}..{hi} (grid {total})")
            by = pg.sql(f"SELECT string_agg(DISTINCT replica, ',') FROM episodes WHERE job = '{j1}'")
            check(by == "A,B", f"job 1's episodes were run by {by}")
            check(pg.sql("SELECT count(*) FROM units WHERE owner IS NOT NULL") == "0", "no lease left held")
            check(pg.sql("SELECT count(*) FROM units WHERE NOT done") == "0", "every unit done")
            check(pg.sql("SELECT version FROM sieve_schema") == "3", "schema version 3 recorded")

            # 3. The same grid on one SQLite server gives the same episodes.
            logs["single"] = open(os.path.join(tmp, "single.log"), "w+")
            single, base_s = start_server(SIEVE, "--init-random", "--init-seed", "3", "--eval-workers", "2",
                                          stderr=logs["single"])
            procs.append(single)
            js = submit(base_s, GRID1)
            rs = wait_for("the single server's job", lambda: done(base_s, js))
            check(rs["status"] == "done", "the single server ran job 1's grid")
            key = lambda e: (e["n"], e["success"], e["length"], [round(x, 9) for x in e["returns"]])  # noqa: E731
            ea = sorted(key(e) for e in get_json(base_a, f"/v1/evaluations/{j1}/episodes")["episodes"])
            es = sorted(key(e) for e in get_json(base_s, f"/v1/evaluations/{js}/episodes")["episodes"])
            check(ea == es and len(ea) == total1, f"the replicas' {len(ea)} episodes equal the single server's "
                  f"{len(es)}" + ("" if ea == es else f": first differences {[x for x in zip(ea, es) if x[0] != x[1]][:3]}"))
            ra = get_json(base_a, f"/v1/evaluations/{j1}")
            rs = get_json(base_s, f"/v1/evaluations/{js}")
            check(ra.get("results", {}).get("cells") == rs.get("results", {}).get("cells"),
                  "results (cells) equal the single server's")
            single.terminate()
            single.wait()

            # 4. Cancel on one replica stops every replica.
            c, base_c = replica("C", pg=pg)
            j3 = submit(base_a, GRID3)
            wait_for("A and C both holding units of job 3", lambda: pg.sql(
                f"SELECT count(DISTINCT owner) FROM units WHERE job = '{j3}' AND owner IS NOT NULL") == "2")
            status, _, body = call(base_c, "DELETE", f"/v1/evaluations/{j3}")
            check(status == 200 and json.loads(body)["status"] == "cancelled", f"DELETE on C answered {status}")
            wait_for("every replica to free job 3's units", lambda: pg.sql(
                f"SELECT count(*) FROM units WHERE job = '{j3}' AND owner IS NOT NULL") == "0", timeout=15)
            settled = pg.sql(f"SELECT count(*) FROM episodes WHERE job = '{j3}'")
            time.sleep(2.5)
            after = pg.sql(f"SELECT count(*) FROM episodes WHERE job = '{j3}'")
            check(settled == after, f"no episode of the cancelled job stored after its units were freed "
                  f"({settled} then {after})")
            check(get_json(base_a, f"/v1/evaluations/{j3}")["status"] == "cancelled", "A reports job 3 cancelled")
            check(pg.sql("SELECT count(*) FROM units WHERE owner IS NOT NULL") == "0", "no lease held after the cancel")

            # 5. deploy/haproxy.cfg in front of A and C: a job through the proxy, and a replica
            # taken out on SIGTERM while the proxy keeps answering.
            if shutil.which("haproxy"):
                proxy_port = free_port()
                env = {**os.environ, "PROXY_BIND": f"127.0.0.1:{proxy_port}",
                       "REPLICA_1": base_a.split("//")[1], "REPLICA_2": base_c.split("//")[1]}
                cfg = os.path.join(ROOT, "deploy", "haproxy.cfg")
                ok = subprocess.run(["haproxy", "-c", "-f", cfg], env=env, capture_output=True, text=True)
                check(ok.returncode == 0, f"deploy/haproxy.cfg is valid: {ok.stdout.strip()[-200:]}{ok.stderr[-300:]}")
                hap = subprocess.Popen(["haproxy", "-db", "-f", cfg], env=env, stdout=subprocess.DEVNULL,
                                       stderr=subprocess.DEVNULL)
                procs.append(hap)
                base_p = f"http://127.0.0.1:{proxy_port}"
                wait_for("the proxy", lambda: _status(base_p, "/v1/ready") == 200, timeout=30)
                j4 = submit(base_p, GRID2)
                r4 = wait_for("job 4 through the proxy", lambda: done(base_p, j4))
                check(r4["status"] == "done" and r4["progress"]["done"] == 5, f"job 4 through the proxy: {r4['status']}")
                c.terminate()
                c.wait(timeout=30)
                codes = []
                for _ in range(20):
                    codes.append(_status(base_p, f"/v1/evaluations/{j4}"))
                    time.sleep(0.1)
                check(codes == [200] * 20, f"the proxy answered 20 GETs while C stopped: {codes}")
                hap.terminate()
                hap.wait(timeout=10)
            else:
                check(False, "haproxy is not installed (scripts/packages.txt names it)")
            for p in (a, c):
                p.terminate()
                p.wait(timeout=30)

            # 6. The password is never logged; refusals are clear.
            for name, f in logs.items():
                f.flush()
                f.seek(0)
                text = f.read() + "".join(startup.get(name, []))
                check(pg.password not in text, f"{name}'s log does not contain the password")
                if name in ("A", "B", "C"):
                    shown = "postgresql://sieve:***@127.0.0.1" if name == "A" else "postgresql://sieve@127.0.0.1"
                    check(shown in text and f"replica {name}" in text,
                          f"{name}'s log names the store ({shown}...) and the replica")
            bad = subprocess.run([SIEVE, "serve", "--init-random", "--port", "0", "--job-store",
                                  pg.url(password="wrong-pw-0451")], capture_output=True, text=True, timeout=60)
            check(bad.returncode != 0 and "cannot connect" in bad.stderr and "wrong-pw-0451" not in bad.stderr,
                  f"a wrong password: exit {bad.returncode}, {bad.stderr.strip().splitlines()[-1:]} ")
            pg.sql("CREATE DATABASE newer")
            pg.sql("CREATE TABLE sieve_schema (version INTEGER NOT NULL); INSERT INTO sieve_schema VALUES (99)",
                   db="newer")
            newer = subprocess.run([SIEVE, "serve", "--init-random", "--port", "0", "--job-store",
                                    pg.url(db="newer")], capture_output=True, text=True, timeout=60)
            check(newer.returncode != 0 and "newer Sieve (schema 99" in newer.stderr and
                  pg.password not in newer.stderr,
                  f"a newer schema: exit {newer.returncode}, {newer.stderr.strip().splitlines()[-1:]}")
        finally:
            for p in procs:
                if p.poll() is None:
                    p.kill()
                    p.wait()
    if failures:
        print(f"{len(failures)} check(s) failed; logs in {tmp}")
        sys.exit(1)
    print("replicas test passed")


if __name__ == "__main__":
    main()
