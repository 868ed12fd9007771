#!/usr/bin/env bash
# Sets up a fresh machine of this kind: system packages, a venv in .venv, the project.
# Idempotent. EXTRAS selects optional extras (default: dev,neural,scale).
set -euo pipefail
cd "$(dirname "$0")/.."
EXTRAS="${EXTRAS:-dev,neural,scale}"
APT_PKGS="libosmesa6 libegl1 libgl1 libgomp1 libusb-1.0-0 redis-server postgresql"
missing=""
for p in $APT_PKGS; do dpkg -s "$p" >/dev/null 2>&1 || missing="$missing $p"; done
if [ -n "$missing" ]; then
  if [ "$(id -u)" = 0 ]; then
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq
    apt-get install -y -qq $missing >/dev/null
  else
    echo "setup: missing system packages:$missing (install them with apt-get as root)" >&2
    exit 1
  fi
fi
PY="${PYTHON:-python3.11}"
if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
  .venv/bin/pip install -q --upgrade pip
fi
.venv/bin/pip install -q -e ".[${EXTRAS}]"
case ",${EXTRAS}," in
  *,neural,*) .venv/bin/pip install -q --no-deps ultralytics==8.4.190 ;;  # FastSAM; --no-deps keeps opencv-python out
esac
# compile the numba registration kernels into their disk cache now (~20 s once), not at the first frame
.venv/bin/python -c "from zeropose.registration import warm_kernels; warm_kernels()"
echo "setup: done (.venv, extras: ${EXTRAS})"
