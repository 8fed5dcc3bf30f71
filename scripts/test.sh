#!/usr/bin/env bash
# Installs dependencies, builds Sieve and runs every test (unit, HTTP, contract, CLI, image).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$root/scripts/build.sh"
if [ -x "$root/scripts/test_deps.sh" ]; then bash "$root/scripts/test_deps.sh"; fi
cd "$root/build"
# Everything but the image, then the image (label container: built with podman and served,
# tests/container; it skips where containers cannot run). Both run; either failing fails.
status=0
ctest --output-on-failure -j "$(nproc)" --timeout 900 -LE container || status=$?
ctest --output-on-failure -L container || status=$?
exit $status
