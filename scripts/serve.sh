#!/usr/bin/env bash
# Installs dependencies, builds Sieve and serves the bundled trained policy with its
# dashboard on http://127.0.0.1:8080/ (extra arguments go to `sieve serve`).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$root/scripts/build.sh"
exec "$root/build/sieve" serve --model "$root/models/default.ckpt" "$@"
