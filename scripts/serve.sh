#!/usr/bin/env bash
# Installs dependencies, builds Sieve and serves the bundled trained policy with its
# dashboard on http://127.0.0.1:8080/ (extra arguments go to `sieve serve`).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$root/scripts/build.sh"
if "$root/build/sieve" serve --help >/dev/null 2>&1; then
  exec "$root/build/sieve" serve --model "$root/models/default.ckpt" "$@"
fi
# Until the server is part of the build: show the benchmark instead.
mkdir -p "$root/out"
"$root/build/sieve" render --grid --size 96 --out "$root/out/contact_sheet.png"
exec "$root/build/sieve" bench sim --episodes 20
