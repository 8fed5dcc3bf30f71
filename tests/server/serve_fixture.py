"""What the Python server tests share: start the built `sieve serve` on a free port and talk
JSON to it with the standard library."""
import json
import re
import subprocess
import time
import urllib.error
import urllib.request


def start_server(sieve, *args, stderr=None, timeout=60, env=None):
    """Starts `sieve serve --port 0 ARGS...`; returns (process, base URL) once /v1/ready is 200.
    process.startup holds the lines it printed on stdout until it listened."""
    proc = subprocess.Popen([sieve, "serve", "--port", "0", *args], stdout=subprocess.PIPE,
                            stderr=stderr or subprocess.DEVNULL, text=True, env=env)
    deadline = time.time() + timeout
    proc.startup = []
    while time.time() < deadline:
        line = proc.stdout.readline()
        proc.startup.append(line)
        m = re.search(r"listening on http://127\.0\.0\.1:(\d+)", line)
        if m:
            base = "http://127.0.0.1:" + m.group(1)
            wait_ready(base, deadline)
            return proc, base
        if proc.poll() is not None:
            break
    proc.kill()
    raise SystemExit("FAIL: the server did not start")


def call(base, method, path, body=None):
    """(status, content type, body bytes) of one request; a JSON body when body is given."""
    data = json.dumps(body).encode() if body is not None else None
    req = urllib.request.Request(base + path, data=data, method=method,
                                 headers={"Content-Type": "application/json"} if data else {})
    try:
        with urllib.request.urlopen(req, timeout=30) as r:
            return r.status, r.headers.get("Content-Type", ""), r.read()
    except urllib.error.HTTPError as e:
        return e.code, e.headers.get("Content-Type", ""), e.read()


def wait_ready(base, deadline=None):
    deadline = deadline or time.time() + 60
    while time.time() < deadline:
        try:
            if call(base, "GET", "/v1/ready")[0] == 200:
                return
        except OSError:
            pass
        time.sleep(0.1)
    raise SystemExit("FAIL: not ready after 60 s")
