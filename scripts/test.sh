#!/usr/bin/env bash
# Runs the whole test suite on a fresh machine: sets up, starts the servers the integration
# tests need (Redis, PostgreSQL on 127.0.0.1), runs pytest, stops the servers.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export PYOPENGL_PLATFORM="${PYOPENGL_PLATFORM:-osmesa}"
if [ -f scripts/services.sh ]; then
  # shellcheck source=/dev/null
  source scripts/services.sh
  services_start
  trap services_stop EXIT
fi
.venv/bin/python -m pytest -q "$@"
