#!/usr/bin/env bash
# Runs the README's curl examples (clients/curl_examples.sh) and the Python client's tests
# against the built binary: `clients/test_clients.sh path/to/sieve`. Exit 77 (skip) without
# curl or python3.
set -euo pipefail
BIN=${1:-build/sieve}
HERE=$(cd "$(dirname "$0")" && pwd)
command -v curl >/dev/null || { echo "SKIP: no curl"; exit 77; }
PY=$(command -v python3 || true)
[[ -n "$PY" ]] || { echo "SKIP: no python3"; exit 77; }
TMP=$(mktemp -d)
cleanup() { [[ -n "${PID:-}" ]] && kill "$PID" 2>/dev/null; wait 2>/dev/null; rm -rf "$TMP"; }
trap cleanup EXIT
"$PY" -c "
import sys; sys.path.insert(0, '$HERE')
from test_sieve_client import png
open('$TMP/front.png','wb').write(png(64,64,1)); open('$TMP/wrist.png','wb').write(png(64,64,2))"
"$BIN" serve --init-random --port 0 > "$TMP/out" 2> "$TMP/err" &
PID=$!
for _ in $(seq 1 300); do grep -q listening "$TMP/out" 2>/dev/null && break; sleep 0.1; done
PORT=$(grep -o '127.0.0.1:[0-9]*' "$TMP/out" | cut -d: -f2)
[[ -n "$PORT" ]] || { echo "FAIL: server did not start"; cat "$TMP/err"; exit 1; }
for _ in $(seq 1 600); do curl -sf "http://127.0.0.1:$PORT/v1/ready" >/dev/null && break; sleep 0.1; done
pass=0; fail=0
if bash "$HERE/curl_examples.sh" "http://127.0.0.1:$PORT" "$TMP/front.png" "$TMP/wrist.png" > "$TMP/curl.log" 2>&1 \
   && grep -q '"actions"' "$TMP/curl.log" && grep -q 'PNG image' "$TMP/curl.log"; then
  pass=$((pass+1)); echo "ok curl examples"
else
  fail=$((fail+1)); echo "FAIL curl examples"; cat "$TMP/curl.log"
fi
kill -TERM "$PID"; wait "$PID" && { pass=$((pass+1)); echo "ok graceful SIGTERM"; } || { fail=$((fail+1)); echo "FAIL exit after SIGTERM"; }
PID=
if SIEVE_BIN="$BIN" "$PY" "$HERE/test_sieve_client.py" -q 2>&1 | tee "$TMP/py.log" | tail -3 && grep -q '^OK' "$TMP/py.log"; then
  pass=$((pass+1))
else
  fail=$((fail+1)); echo "FAIL python client"; cat "$TMP/py.log"
fi
echo "$pass passed, $fail failed"
[[ $fail -eq 0 ]]
