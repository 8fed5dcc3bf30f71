#!/usr/bin/env bash
# The curl examples of the README, runnable: `clients/curl_examples.sh [BASE_URL] [FRONT.png] [WRIST.png]`.
# Set SIEVE_API_KEY when the server was started with --api-key-file. Each example prints
# its answer; the script stops at the first failing request (curl --fail-with-body).
set -euo pipefail
BASE=${1:-http://127.0.0.1:8080}
FRONT=${2:-front.png}
WRIST=${3:-wrist.png}
AUTH=()
if [[ -n "${SIEVE_API_KEY:-}" ]]; then AUTH=(-H "Authorization: Bearer $SIEVE_API_KEY"); fi
C=(curl -sS --fail-with-body "${AUTH[@]}")

echo "# liveness and readiness"
curl -sS --fail-with-body "$BASE/v1/health"; echo
curl -sS --fail-with-body "$BASE/v1/ready"; echo

echo "# what the model expects"
"${C[@]}" "$BASE/v1/model" | cut -c1-400

echo "# multipart upload: one camera, the preference in words"
"${C[@]}" -F front=@"$FRONT" -F instruction="press the button quickly" "$BASE/v1/act" | cut -c1-600

echo "# both cameras, state, keep 45% of the visual tokens, a request id"
"${C[@]}" -F front=@"$FRONT" -F wrist=@"$WRIST" -F instruction="open the drawer carefully" \
  -F state=0,0.5,0.2,1 -F keep_ratio=0.45 -F request_id=demo-1 "$BASE/v1/act" | cut -c1-600

echo "# JSON with base64 images and explicit weights (efficiency, safety)"
printf '{"instruction":"close the window","preference":[0.2,0.8],"images":{"front":"%s"}}' \
  "$(base64 -w0 "$FRONT")" > /tmp/sieve_act.json
"${C[@]}" -H 'Content-Type: application/json' --data @/tmp/sieve_act.json "$BASE/v1/act" | cut -c1-600

echo "# the kept patches as a PNG"
"${C[@]}" -F front=@"$FRONT" -F wrist=@"$WRIST" -F instruction="open the drawer" -o /tmp/sieve_overlay.png \
  "$BASE/v1/act/overlay"
file /tmp/sieve_overlay.png 2>/dev/null || ls -l /tmp/sieve_overlay.png

echo "# Prometheus metrics"
"${C[@]}" "$BASE/metrics" | grep -E '^sieve_(http_requests_total|batch_size_count)'
