#!/usr/bin/env bash
# The server figures, measured in one run on loopback (bounded: at most 64 connections,
# 60 s of load). Usage: tests/server/bench_server.sh BUILD_DIR [OUT.json]
# MODEL=CKPT benchmarks that checkpoint; otherwise an untrained policy of the default size.
#   1. HTTP /v1/act latency (1 client) at keep 1.0 / 0.5 / 0.45 vs the in-process forward of the same input
#      (decoded, same k), with the in-process cost of each stage (parse + PNG decode, validation,
#      forward, answer) and the batching ceiling (forward of 16 copies per item vs B = 1, on one
#      thread as the server's workers run it)
#   2. throughput at 16 concurrent clients, dynamic batching on vs off
#   3. 64 connections x 60 s of mixed act + health: 5xx, health p99, RSS before/after
#   4. the peer: Sieve's OpenVLA route POST /act against an OpenVLA-style Python server
#      (clients/openvla_reference_server.py: FastAPI + uvicorn + the PyTorch twin, the pattern of
#      OpenVLA's deploy.py) serving the same checkpoint; the same load client and body (json-numpy
#      frames, the chunk back), p50 at 1 client and throughput at 16. Skipped, with a line saying
#      so, where python3-fastapi, python3-uvicorn or python3-torch is missing.
# SERVE_ARGS are added to every `sieve serve` (e.g. "--workers 2").
set -euo pipefail
B=${1:-build}
OUT=${2:-/tmp/sieve_bench.json}
LOAD=$B/tests/server/sieve_load
SIEVE=$B/sieve
LOAD_SECONDS=${LOAD_SECONDS:-60}
TMP=$(mktemp -d)
PID=
cleanup() { [[ -n "$PID" ]] && kill "$PID" 2>/dev/null; wait 2>/dev/null || true; rm -rf "$TMP"; }
trap cleanup EXIT
if [[ -n "${MODEL:-}" ]]; then cp "$MODEL" "$TMP/m.ckpt"; else "$SIEVE" serve --save-init "$TMP/m.ckpt" > /dev/null; fi

start() {  # start ARGS...: serve the checkpoint on a free port, wait for readiness
  # shellcheck disable=SC2086
  "$SIEVE" serve --model "$TMP/m.ckpt" --port 0 ${SERVE_ARGS:-} "$@" > "$TMP/out" 2> "$TMP/err" &
  PID=$!
  for _ in $(seq 1 300); do grep -q listening "$TMP/out" 2>/dev/null && break; sleep 0.1; done
  PORT=$(grep -o '127.0.0.1:[0-9]*' "$TMP/out" | cut -d: -f2)
  for _ in $(seq 1 600); do curl -sf "http://127.0.0.1:$PORT/v1/ready" > /dev/null && break; sleep 0.1; done
}
stop() { kill -TERM "$PID"; wait "$PID" || true; PID=; }

echo "{" > "$OUT"
printf '"load_average_before": "%s",\n' "$(cut -d' ' -f1-3 /proc/loadavg)" >> "$OUT"
start
for k in 1.0 0.5 0.45; do
  echo "== keep $k: HTTP, 1 client" >&2
  "$LOAD" --port "$PORT" --clients 1 --seconds 8 --health 0 --keep "$k" > "$TMP/h.json" || true
  echo "== keep $k: in-process forward" >&2
  # One OpenMP thread, as the server's workers run a batch (EngineOptions::batch_threads).
  OMP_NUM_THREADS=1 "$LOAD" --inprocess "$TMP/m.ckpt" --keep "$k" --n 400 > "$TMP/i.json"
  printf '"http_keep_%s": %s,\n"inprocess_keep_%s": %s,\n' "$k" "$(cat "$TMP/h.json")" "$k" "$(cat "$TMP/i.json")" >> "$OUT"
done
for k in 0.5 1.0; do
  echo "== 16 clients, keep $k, batching on" >&2
  "$LOAD" --port "$PORT" --clients 16 --seconds 10 --health 0 --keep $k > "$TMP/t.json" || true
  printf '"throughput_on_keep_%s": %s,\n' $k "$(cat "$TMP/t.json")" >> "$OUT"
done
curl -s "http://127.0.0.1:$PORT/metrics" | grep -E '^sieve_batch_size_(sum|count)' >&2
stop
start --no-batching
for k in 0.5 1.0; do
  echo "== 16 clients, keep $k, batching off" >&2
  "$LOAD" --port "$PORT" --clients 16 --seconds 10 --health 0 --keep $k > "$TMP/t.json" || true
  printf '"throughput_off_keep_%s": %s,\n' $k "$(cat "$TMP/t.json")" >> "$OUT"
done
stop
# Where a throughput gain comes from on 2 cores: the second core, used here without batching.
start --no-batching --workers 2
echo "== 16 clients, keep 0.5, batching off, 2 workers" >&2
"$LOAD" --port "$PORT" --clients 16 --seconds 10 --health 0 --keep 0.5 > "$TMP/t.json" || true
printf '"throughput_off_2workers_keep_0.5": %s,\n' "$(cat "$TMP/t.json")" >> "$OUT"
stop
start
echo "== 64 connections, ${LOAD_SECONDS} s, act + health" >&2
"$LOAD" --port "$PORT" --clients 64 --seconds "$LOAD_SECONDS" --health 0.5 --keep 0.5 --pid "$PID" > "$TMP/l.json" || true
printf '"load_64": %s,\n' "$(cat "$TMP/l.json")" >> "$OUT"
stop
# 4. the peer, side by side: Sieve's /act, then the Python reference on the same checkpoint.
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
openvla_load() {  # openvla_load NAME PORT: 1 and 16 clients with the OpenVLA-OFT body
  for c in 1 16; do
    echo "== POST /act (OpenVLA body), $c clients: $1" >&2
    "$LOAD" --port "$2" --openvla 1 --clients $c --seconds 8 --health 0 --keep 0.5 > "$TMP/p.json" || true
    printf '"openvla_%s_%s": %s,\n' "$1" $c "$(cat "$TMP/p.json")" >> "$OUT"
  done
}
start
openvla_load sieve "$PORT"
stop
if /usr/bin/python3 -c "import fastapi, uvicorn, torch" 2>/dev/null; then
  PEER_PORT=$(/usr/bin/python3 -c "import socket; s=socket.socket(); s.bind(('127.0.0.1', 0)); print(s.getsockname()[1])")
  /usr/bin/python3 "$ROOT/clients/openvla_reference_server.py" --checkpoint "$TMP/m.ckpt" --port "$PEER_PORT" 2> "$TMP/peer_err" &
  PID=$!
  for _ in $(seq 1 600); do curl -sf "http://127.0.0.1:$PEER_PORT/health" > /dev/null && break; sleep 0.1; done
  openvla_load peer "$PEER_PORT"  # the Python reference (FastAPI + PyTorch)
  stop
else
  echo "== the Python peer is skipped: install python3-fastapi python3-uvicorn python3-torch (scripts/install_deps.sh --dev)" >&2
fi
printf '"load_average_after": "%s"\n}\n' "$(cut -d' ' -f1-3 /proc/loadavg)" >> "$OUT"
python3 - "$OUT" <<'PY'
import json, sys
j = json.load(open(sys.argv[1]))
print(f"load average before {j['load_average_before']}, after {j['load_average_after']}")
for k in ("1.0", "0.5", "0.45"):
    h, ip = j[f"http_keep_{k}"]["act"], j[f"inprocess_keep_{k}"]
    i = ip["forward"]
    print(f"keep {k} (k={ip['k']}): HTTP p50 {h['p50_ms']:.3f} ms p99 {h['p99_ms']:.3f} | in-process forward p50 {i['p50_ms']:.3f} p99 {i['p99_ms']:.3f} | ratio p50 {h['p50_ms']/i['p50_ms']:.2f}")
    st = ip["stages"]
    print("    in-process p50 ms: " + ", ".join(f"{n} {st[n]['p50_ms']:.3f}" for n in ("json_parse", "parse_decode", "parse_decode_raw", "make_input", "forward", "respond")) +
          f"; engine hand-off {ip['engine_handoff']['p50_ms']:.3f}")
    b = ip["batching"]
    print(f"    batch of {b['batch']}: {b['per_item_forward']['p50_ms']:.3f} ms per item vs B=1 {b['b1_forward']['p50_ms']:.3f} ms: in-process gain {b['gain_p50']:.2f}x wall, {b['cpu_gain_p50']:.2f}x CPU time ({b['per_item_cpu']['p50_ms']:.3f} vs {b['b1_cpu']['p50_ms']:.3f} ms)")
for k in ("0.5", "1.0"):
    on, off = j[f"throughput_on_keep_{k}"], j[f"throughput_off_keep_{k}"]
    r_on, r_off = on["act_per_second"], off["act_per_second"]
    print(f"16 clients keep {k}: batching on {r_on:.1f} req/s (p50 {on['act']['p50_ms']:.1f} ms), off {r_off:.1f} req/s (p50 {off['act']['p50_ms']:.1f} ms), ratio {r_on/r_off:.2f}")
w2 = j["throughput_off_2workers_keep_0.5"]
print(f"16 clients keep 0.5, batching off, 2 workers: {w2['act_per_second']:.1f} req/s (p50 {w2['act']['p50_ms']:.1f} ms)")
l = j["load_64"]
for c in (1, 16):
    sv, pe = j.get(f"openvla_sieve_{c}"), j.get(f"openvla_peer_{c}")
    if sv and pe and sv["act"].get("n") and pe["act"].get("n"):
        print(f"POST /act (OpenVLA body), {c} clients: Sieve p50 {sv['act']['p50_ms']:.2f} ms, {sv['act_per_second']:.0f} req/s | "
              f"Python reference p50 {pe['act']['p50_ms']:.2f} ms, {pe['act_per_second']:.0f} req/s | "
              f"p50 ratio {pe['act']['p50_ms']/sv['act']['p50_ms']:.1f}x, throughput ratio {sv['act_per_second']/pe['act_per_second']:.1f}x; "
              f"statuses {sv['statuses']} / {pe['statuses']}")
    elif sv:
        print(f"POST /act (OpenVLA body), {c} clients: Sieve p50 {sv['act'].get('p50_ms', 0):.2f} ms; no peer figures")
print(f"64 conn load: act {l['act']['n']} (p50 {l['act'].get('p50_ms',0):.1f} ms), health p99 {l['health'].get('p99_ms',0):.2f} ms, 5xx {l['server_5xx']}, conn errors {l['connection_errors']} {l.get('connection_error_kinds', {})}, statuses {l['statuses']}, RSS {l['rss_kb_before']} -> {l['rss_kb_after']} kB, every 5 s {l['rss_kb_every_5s']}")
PY
