#!/usr/bin/env bash
# Installs dependencies, builds Sieve and runs every test (unit, HTTP, contract, CLI).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$root/scripts/build.sh"
if [ -x "$root/scripts/test_deps.sh" ]; then bash "$root/scripts/test_deps.sh"; fi
cd "$root/build"
ctest --output-on-failure -j "$(nproc)" --timeout 900
