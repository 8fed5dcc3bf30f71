#!/usr/bin/env bash
# Test-only npm tools from lock files: the OpenAPI linter and JSON-schema validator of the
# contract tests (tests/server/contract) and playwright-core for the dashboard's browser test
# (tests/browser; the browser itself is Debian's chromium). Without them those tests skip.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
if ! command -v npm >/dev/null; then
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -q --no-install-recommends npm || true
fi
for dir in "$root/tests/server/contract" "$root/tests/browser"; do
  if [ -f "$dir/package-lock.json" ] && command -v npm >/dev/null; then
    if [ ! -d "$dir/node_modules" ] || [ "$dir/package-lock.json" -nt "$dir/node_modules" ]; then
      npm ci --prefix "$dir" --no-audit --no-fund --loglevel=error
    fi
  fi
done
