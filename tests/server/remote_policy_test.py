#!/usr/bin/env python3
"""Remote policies: the evaluation grid driving a policy server over HTTP.

1. A Sieve server on loopback serves models/default.ckpt. `sieve eval --policy-url` of it with
   --protocol sieve and with --protocol openvla --openvla-oft gives the same successes, lengths
   and returns per cell as `sieve eval --model` of the same checkpoint on the same seeds.
2. A misbehaving remote (this file's own HTTP server): one that never answers in time, one that
   answers 500, one that answers garbage, and one that dies mid-run. Episodes end as policy
   errors, counted apart; after --max-policy-errors in a row the run stops with a clear
   message, exit status 1 and no JSON written; a remote that fails now and then leaves a
   complete report with its policy errors counted.
3. Evaluation jobs: a job naming a host outside --allow-policy-host is refused with 422 and the
   remote sees no connection; a job against the server itself (loopback allowed) finishes with
   the local results; a job against a dying remote fails with the message, marks its episodes
   policy_error, and leaves the server healthy; headers and the URL query reach the remote
   but never the job's JSON or the server's log.

    python3 remote_policy_test.py path/to/sieve
"""
import http.server
import json
import os
import re
import subprocess
import sys
import tempfile
import threading
import time

from serve_fixture import call as fixture_call, start_server

SIEVE = sys.argv[1]
MODEL = os.path.join(os.environ.get("SIEVE_HOME", "."), "models", "default.ckpt")
TASKS = "drawer-open,goal-press-red"
failures = []


def check(cond, msg):
    print(("ok  " if cond else "FAIL"), msg, flush=True)
    if not cond:
        failures.append(msg)


def start(*extra, log=None):
    return start_server(SIEVE, "--model", MODEL, "--no-batching", *extra, stderr=log)


def call(base, method, path, body=None):
    status, _, data = fixture_call(base, method, path, body)
    return status, data


def wait_job(base, job_id, timeout=240):
    deadline = time.time() + timeout
    while time.time() < deadline:
        status, body = call(base, "GET", "/v1/evaluations/" + job_id)
        j = json.loads(body)
        if j["status"] in ("done", "failed", "cancelled"):
            return j
        time.sleep(0.3)
    raise SystemExit("FAIL: job " + job_id + " did not finish")


def run_eval(args, out):
    p = subprocess.run([SIEVE, "eval", "--suite", TASKS, "--episodes", "2", "--preference", "balanced;carefully",
                        "--json", out, *args], capture_output=True, text=True, timeout=600)
    return p


def cells(path):
    with open(path) as f:
        return [(c["task"], c["preference"]["label"], c["episodes"], c["successes"], c["mean_length"],
                 c["returns"]["efficiency"], c["returns"]["safety"]) for c in json.load(f)["cells"]]


class Remote(http.server.ThreadingHTTPServer):
    """A policy server that misbehaves on purpose. mode: slow | 500 | garbage | flaky | die;
    every request's path and headers are kept."""
    daemon_threads = True

    def __init__(self, mode, die_after=0):
        self.mode, self.die_after, self.count, self.seen = mode, die_after, 0, []
        self.lock = threading.Lock()
        super().__init__(("127.0.0.1", 0), Handler)
        threading.Thread(target=self.serve_forever, daemon=True).start()

    def handle_error(self, request, client_address):
        pass

    def die(self):
        self.shutdown()
        self.server_close()  # connections are refused from now on

    @property
    def url(self):
        return "http://127.0.0.1:%d" % self.server_address[1]


ACTION = json.dumps({"actions": [[0.0, 0.0, 0.0, 1.0]] * 4, "pruning": {"k": 0, "kept_indices": []}}).encode()
MODEL_INFO = json.dumps({"name": "remote", "version": "test", "hash": "sha256:0",
                         "architecture": {"image_size": 64}, "action": {"dim": 4, "chunk": 4}}).encode()


class Handler(http.server.BaseHTTPRequestHandler):
    protocol_version = "HTTP/1.1"
    wbufsize = 1 << 16  # one write per answer (unbuffered, headers and body wait on delayed ACKs)

    def log_message(self, *a):
        pass

    def answer(self, status, body, ctype="application/json"):
        try:
            self.send_response(status)
            self.send_header("Content-Type", ctype)
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)
            self.wfile.flush()
        except (BrokenPipeError, ConnectionResetError):
            pass  # the client gave up waiting (the slow remote)

    def do_GET(self):
        self.server.seen.append((self.path, dict(self.headers)))
        self.answer(200, MODEL_INFO)

    def do_POST(self):
        n = int(self.headers.get("Content-Length", "0"))
        self.rfile.read(n)
        s = self.server
        with s.lock:
            s.count += 1
            s.seen.append((self.path, dict(self.headers)))
            count = s.count
        if s.mode == "slow":
            time.sleep(1.0)
            return self.answer(200, ACTION)
        if s.mode == "500":
            return self.answer(500, b'{"error": "the model crashed"}')
        if s.mode == "garbage":
            return self.answer(200, b"<html>not json</html>", "text/html")
        if s.mode == "flaky":  # every 150th call fails (retries are off): about every other episode
            return self.answer(503, b"busy") if count % 150 == 0 else self.answer(200, ACTION)
        if s.mode == "die":
            if count > s.die_after:
                threading.Thread(target=s.die, daemon=True).start()
                self.close_connection = True
                return
            return self.answer(200, ACTION)
        return self.answer(200, ACTION)


def main():
    tmp = tempfile.mkdtemp(prefix="sieve-remote-")
    log_path = os.path.join(tmp, "server.log")
    log = open(log_path, "w")
    server, base = start("--allow-policy-host", "127.0.0.1", "--data-dir", os.path.join(tmp, "data"), log=log)
    try:
        # 0. The shipped model's training log comes with the checkout (models/default_run).
        status, body = call(base, "GET", "/v1/training")
        tr = json.loads(body) if status == 200 else {}
        with open(MODEL[:-len(".ckpt")] + ".json") as f:
            shipped_stage = json.load(f)["stage"]  # the stage the manifest says made the policy
        check(status == 200 and len(tr.get("metrics", [])) >= 10 and tr.get("stage") == shipped_stage,
              f"/v1/training answers for models/default.ckpt on a checkout ({status}, {len(tr.get('metrics', []))} rows, "
              f"stage {tr.get('stage')} against the manifest's {shipped_stage})")

        # 1. Remote equals local, both protocols.
        local = run_eval(["--model", MODEL], os.path.join(tmp, "local.json"))
        check(local.returncode == 0, "local sieve eval ran: " + local.stderr[-300:])
        remote = run_eval(["--policy-url", base, "--protocol", "sieve"], os.path.join(tmp, "sieve.json"))
        check(remote.returncode == 0, "remote sieve eval (--protocol sieve) ran: " + remote.stderr[-300:])
        m = re.search(r"(\d+) decisions from \S+ in [\d.]+ s: ([\d.]+) decisions/s", remote.stderr)
        check(m is not None, "the remote run prints its decisions/s")
        if m:
            print("    sieve protocol:", m.group(0))
        ovla = run_eval(["--policy-url", base, "--protocol", "openvla", "--openvla-oft"], os.path.join(tmp, "openvla.json"))
        check(ovla.returncode == 0, "remote sieve eval (--protocol openvla --openvla-oft) ran: " + ovla.stderr[-300:])
        if not failures:
            L = cells(os.path.join(tmp, "local.json"))
            check(L == cells(os.path.join(tmp, "sieve.json")), "--protocol sieve: every cell equals the local run")
            check(L == cells(os.path.join(tmp, "openvla.json")), "--protocol openvla: every cell equals the local run")
            with open(os.path.join(tmp, "sieve.json")) as f:
                rep = json.load(f)
            check(rep["policy"]["url"] == base and rep["policy"]["protocol"] == "sieve" and rep["policy_errors"] == 0,
                  "the report names the remote and counts no policy error")

        # 2. Misbehaving remotes.
        quick = ["--timeout-ms", "300", "--retries", "1", "--max-policy-errors", "3", "--workers", "1"]
        for mode, what in (("slow", "within 300 ms"), ("500", "HTTP 500"), ("garbage", "not an action")):
            r = Remote(mode)
            out = os.path.join(tmp, mode + ".json")
            p = run_eval(["--policy-url", r.url, *quick], out)
            check(p.returncode == 1, f"{mode}: sieve eval exits 1 (got {p.returncode})")
            check("failed 3 episodes in a row" in p.stderr and what in p.stderr,
                  f"{mode}: the message says 3 episodes in a row failed and why: " + p.stderr.strip()[-240:])
            check(not os.path.exists(out), f"{mode}: no JSON written")
            calls = sum(1 for path, _ in r.seen if path == "/v1/act")
            # Three episodes; a timeout or a 500 is tried again once, a garbage answer is not.
            expect = 3 if mode == "garbage" else 3 * 2
            check(calls == expect, f"{mode}: {calls} calls to /v1/act, expected {expect} (timeout and retry honoured)")
            r.shutdown()
        r = Remote("flaky")
        out = os.path.join(tmp, "flaky.json")
        p = run_eval(["--policy-url", r.url, "--retries", "0", "--max-policy-errors", "3", "--workers", "1"], out)
        check(p.returncode == 0, "flaky: the run completes: " + p.stderr[-200:])
        if p.returncode == 0:
            with open(out) as f:
                rep = json.load(f)
            errs = rep["policy_errors"]
            total = sum(c["episodes"] + c["policy_errors"] for c in rep["cells"])
            check(errs > 0 and total == 8, f"flaky: {errs} policy errors counted apart, {total} of 8 episodes accounted")
            check(all(c["episodes"] + c["policy_errors"] == 2 for c in rep["cells"]), "flaky: every cell has its 2 episodes")
            with open(os.path.join(tmp, "flaky.md")) as f:
                md = f.read()
            check("policy error" in md and "| policy errors |" in md, "flaky: the Markdown tables count policy errors")
        r.shutdown()

        # 3. Evaluation jobs.
        grid = {"tasks": TASKS.split(","), "preferences": ["balanced", "carefully"], "episodes": 2, "keep_ratios": [0.5]}
        other, other_base = start()  # no --allow-policy-host
        try:
            r = Remote("ok")
            status, body = call(other_base, "POST", "/v1/evaluations", {**grid, "policy": {"url": r.url}})
            check(status == 422 and b"allow-policy-host" in body, f"a host outside the allowlist: 422 ({status} {body[:120]!r})")
            time.sleep(0.5)
            check(len(r.seen) == 0, "the refused remote saw no connection")
            r.shutdown()
            status, body = call(other_base, "POST", "/v1/evaluations",
                                {**grid, "policy": {"url": "file:///etc/passwd"}})
            check(status == 422, f"a file:// policy URL: 422 ({status})")
        finally:
            other.terminate()
            other.wait(timeout=30)

        status, body = call(base, "POST", "/v1/evaluations", {**grid, "name": "remote self", "videos": 1, "policy": {"url": base}})
        check(status == 202, f"a job against the server itself is accepted ({status} {body[:160]!r})")
        if status == 202:
            j = wait_job(base, json.loads(body)["id"])
            check(j["status"] == "done", "the loopback job finished: " + str(j.get("error")))
            check(j["policy"] == {"kind": "remote", "url": base, "protocol": "sieve"}, "the job names its policy")
            res = call(base, "GET", "/v1/evaluations/" + j["id"])[1]
            got = [(c["task"], c["preference"]["label"], c["episodes"], c["successes"], c["mean_length"],
                    c["returns"][0], c["returns"][1]) for c in json.loads(res)["results"]["cells"]]
            if os.path.exists(os.path.join(tmp, "local.json")):
                check(got == cells(os.path.join(tmp, "local.json")), "the loopback job's cells equal the local run")
            eps = json.loads(call(base, "GET", f"/v1/evaluations/{j['id']}/episodes")[1])["episodes"]
            with_video = [e["n"] for e in eps if e["video"]]
            check(with_video == [0, 2, 4, 6], f"the loopback job recorded the first episode of each cell ({with_video})")
            vs, vb = call(base, "GET", f"/v1/evaluations/{j['id']}/episodes/0/video")
            check(vs == 200 and vb[:4] == bytes.fromhex("1a45dfa3"), "its video is a WebM")
            status, lst = call(base, "GET", "/v1/evaluations")
            check(any(e["id"] == j["id"] and e["policy"]["kind"] == "remote" for e in json.loads(lst)["evaluations"]),
                  "the job list shows the policy")

        r = Remote("die", die_after=12)
        secret_url = r.url + "/?token=q-secret-77"
        status, body = call(base, "POST", "/v1/evaluations",
                            {**grid, "name": "dying remote",
                             "policy": {"url": secret_url, "headers": {"Authorization": "Bearer h-secret-42"},
                                        "timeout_ms": 500, "retries": 1, "max_consecutive_errors": 3}})
        check(status == 202, f"a job against a remote that dies is accepted ({status})")
        if status == 202:
            job_id = json.loads(body)["id"]
            t0 = time.time()
            j = wait_job(base, job_id)
            check(j["status"] == "failed" and "3 episodes in a row" in (j["error"] or ""),
                  "the job fails with the message: " + str(j.get("error")))
            eps = json.loads(call(base, "GET", f"/v1/evaluations/{job_id}/episodes")[1])["episodes"]
            bad = [e for e in eps if e["policy_error"]]
            check(len(bad) >= 3 and all(not e["success"] for e in bad), f"{len(bad)} episodes marked policy_error")
            check(call(base, "GET", "/v1/health")[0] == 200, "the server stays healthy")
            full = call(base, "GET", "/v1/evaluations/" + job_id)[1]
            check(b"secret" not in full and b"secret" not in call(base, "GET", "/v1/evaluations")[1],
                  "no header value or URL query in the job's JSON")
            res = json.loads(full)["results"]
            check(res["policy_errors"] == len(bad), "the job's results count the policy errors")
            got_auth = [h.get("Authorization") for path, h in r.seen if path.startswith("/v1/act")]
            check(got_auth and all(a == "Bearer h-secret-42" for a in got_auth), "the header reached the remote")
            check(all("token=q-secret-77" in path for path, _ in r.seen), "the URL query reached the remote")
            csv = call(base, "GET", f"/v1/evaluations/{job_id}/results.csv")[1].decode()
            check(",policy_errors," in csv.splitlines()[0], "the CSV has a policy_errors column")
            print(f"    dying remote: job failed {time.time() - t0:.1f} s after submission")
        check(call(base, "GET", "/v1/health")[0] == 200, "the server answers after every job")

        # 4. The Python reference remote (OpenVLA's deploy.py pattern, the PyTorch twin of the
        # policy), where its Debian packages are installed (scripts/install_deps.sh --dev).
        probe = subprocess.run(["/usr/bin/python3", "-c", "import fastapi, uvicorn, torch"], capture_output=True)
        if probe.returncode != 0:
            print("skip the Python reference remote: python3-fastapi, python3-uvicorn or python3-torch is missing")
        else:
            import socket
            s = socket.socket()
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
            s.close()
            root = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..")
            peer = subprocess.Popen(["/usr/bin/python3", os.path.join(root, "clients", "openvla_reference_server.py"),
                                     "--checkpoint", MODEL, "--port", str(port)], stderr=subprocess.DEVNULL)
            try:
                url = "http://127.0.0.1:%d" % port
                deadline = time.time() + 60
                while time.time() < deadline:
                    try:
                        if call(url, "GET", "/health")[0] == 200:
                            break
                    except OSError:
                        time.sleep(0.3)
                p = run_eval(["--policy-url", url, "--protocol", "openvla", "--openvla-oft"], os.path.join(tmp, "peer.json"))
                check(p.returncode == 0, "the Python reference remote is evaluated: " + p.stderr[-200:])
                if p.returncode == 0 and os.path.exists(os.path.join(tmp, "local.json")):
                    # The twin is another float implementation (PyTorch's kernels round otherwise), so an
                    # action a rounding away from a threshold can end an episode a step sooner or later:
                    # the same cells and successes, and each cell's mean length within one step.
                    peer_cells, local_cells = cells(os.path.join(tmp, "peer.json")), cells(os.path.join(tmp, "local.json"))
                    same = len(peer_cells) == len(local_cells) and all(
                        a[:4] == b[:4] and abs(a[4] - b[4]) <= 1.0 for a, b in zip(peer_cells, local_cells))
                    check(same, "the PyTorch twin behind FastAPI gives the local run's successes, and its lengths "
                                "within a step: " + str([(a[:5], b[4]) for a, b in zip(peer_cells, local_cells)]))
            finally:
                peer.terminate()
                peer.wait(timeout=30)
    finally:
        server.terminate()
        server.wait(timeout=60)
        log.close()
    with open(log_path) as f:
        text = f.read()
    check("secret" not in text, "no credential in the server's log")
    if failures:
        print(f"remote: {len(failures)} failed")
        sys.exit(1)
    print("remote: all passed")


if __name__ == "__main__":
    main()
