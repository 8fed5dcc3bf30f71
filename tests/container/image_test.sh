#!/usr/bin/env bash
# The image as a user gets it: scripts/build_image.sh builds the Dockerfile with its defaults
# (podman, a locally made debian:12 base), then `sieve serve` runs in a container with the
# image's entry point, and /v1/ready must answer 200 with the shipped model loaded. Skips (77)
# where containers cannot run here (build_image.sh says why).
# Usage: image_test.sh
set -u
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
build="$root/scripts/build_image.sh"
tag=localhost/sieve:test
name="sieve-image-test-$$"
pm() { bash "$build" --podman "$@"; }

t0=$SECONDS
bash "$build" --tag "$tag"
rc=$?
if [ $rc -eq 77 ]; then echo "skip: containers cannot run here (see above)"; exit 77; fi
[ $rc -eq 0 ] || { echo "FAIL: the image did not build (exit $rc)"; exit 1; }
echo "image built in $((SECONDS - t0)) s"

port="$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')"
trap 'pm rm -f "$name" >/dev/null 2>&1' EXIT
pm run -d --name "$name" --network host --no-healthcheck "$tag" \
  serve --host 127.0.0.1 --port "$port" --data-dir /var/lib/sieve >/dev/null ||
  { echo "FAIL: the container did not start"; exit 1; }
t1=$SECONDS
code=000
while [ $((SECONDS - t1)) -lt 120 ]; do
  code="$(curl -s -o /dev/null -w '%{http_code}' "http://127.0.0.1:$port/v1/ready" || true)"
  [ "$code" = 200 ] && break
  if [ "$(pm inspect -f '{{.State.Running}}' "$name" 2>/dev/null)" != true ]; then break; fi
  sleep 1
done
if [ "$code" != 200 ]; then
  echo "FAIL: /v1/ready answered $code; the container's log:"
  pm logs "$name" 2>&1 | tail -30
  exit 1
fi
echo "/v1/ready: 200 after $((SECONDS - t1)) s"
user="$(pm exec "$name" id -un)"
[ "$user" = sieve ] || { echo "FAIL: the server runs as '$user', not sieve"; exit 1; }
model="$(curl -sf "http://127.0.0.1:$port/v1/model" | head -c 300)"
echo "/v1/model: $model"
echo "PASS: the image builds and serves (as user $user)"
