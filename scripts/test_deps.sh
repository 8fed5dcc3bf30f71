#!/usr/bin/env bash
# Test-only npm tools (OpenAPI linter, JSON-schema validator) for the contract tests, from
# the lock file in tests/server/contract. Without them the contract test skips.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
dir="$root/tests/server/contract"
if ! command -v npm >/dev/null; then
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -q --no-install-recommends npm || true
fi
if [ -f "$dir/package-lock.json" ] && command -v npm >/dev/null; then
  if [ ! -d "$dir/node_modules" ] || [ "$dir/package-lock.json" -nt "$dir/node_modules" ]; then
    npm ci --prefix "$dir" --no-audit --no-fund --loglevel=error
  fi
fi
