#!/usr/bin/env bash
# Set up LUIVITON on a fresh Debian/Ubuntu machine: headless EGL (Mesa), the runtime venv
# (.venv, no torch) and, with --train, the training/export venv (.venv-train, torch 2.13.0 CPU).
set -euo pipefail
cd "$(dirname "$0")"
PY=${PYTHON:-python3}

have_gl() {
  ldconfig -p 2>/dev/null | grep -q libEGL_mesa && ldconfig -p 2>/dev/null | grep -q 'libGL.so.1' \
    && ls /usr/lib/*/dri/swrast_dri.so >/dev/null 2>&1
}
if ! have_gl; then
  if command -v apt-get >/dev/null && [ "$(id -u)" = 0 ]; then
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
      libegl1 libgl1 libegl-mesa0 libgl1-mesa-dri libgbm1 >/dev/null
  else
    echo "warning: headless EGL libraries missing; install: libegl1 libgl1 libegl-mesa0 libgl1-mesa-dri libgbm1" >&2
  fi
fi

[ -x .venv/bin/python ] || "$PY" -m venv .venv
# [ray]: the distributed batch engine, so the test suite runs the Ray tests too
.venv/bin/python -m pip install -q --disable-pip-version-check -e ".[test,ray]"

if [ "${1:-}" = "--train" ]; then
  [ -x .venv-train/bin/python ] || "$PY" -m venv .venv-train
  # torch first and pinned: anything unpinned would pull a multi-GB CUDA build
  .venv-train/bin/python -m pip install -q --disable-pip-version-check torch==2.13.0
  .venv-train/bin/python -m pip install -q --disable-pip-version-check -r tools/train_torch/requirements.txt -e ".[test]"
fi
echo "setup done"
