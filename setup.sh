#!/usr/bin/env bash
# Set up LUIVITON on a fresh Debian/Ubuntu machine: headless EGL (Mesa), the runtime venv
# (.venv, no torch), the Khronos glTF validator the tests drive (npm, pinned by its lock file);
# with --train the training/export venv (.venv-train, torch 2.13.0 CPU); with --blender
# .venv-blender (Python 3.11 + bpy 4.5.18: Blender as a module, ~370 MB) for the Blender import
# test and the Blender add-on.
set -euo pipefail
cd "$(dirname "$0")"
PY=${PYTHON:-python3}
TRAIN=0 BLENDER=0
for arg in "$@"; do
  case "$arg" in
    --train) TRAIN=1 ;;
    --blender) BLENDER=1 ;;
    *) echo "usage: setup.sh [--train] [--blender]" >&2; exit 2 ;;
  esac
done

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
# compat editable mode puts the repo root on the path, so tests, benches and tools import
# tools.synth, bench.* and tests.* as packages (no sys.path edits)
.venv/bin/python -m pip install -q --disable-pip-version-check -e ".[test,ray]" --config-settings editable_mode=compat

if command -v npm >/dev/null; then
  npm ci --prefix tools/gltf_validator --no-audit --no-fund --loglevel=error >/dev/null
else
  echo "warning: npm not found; the glTF validator tests will be skipped (install nodejs + npm)" >&2
fi

if [ "$TRAIN" = 1 ]; then
  [ -x .venv-train/bin/python ] || "$PY" -m venv .venv-train
  # torch first and pinned: anything unpinned would pull a multi-GB CUDA build
  .venv-train/bin/python -m pip install -q --disable-pip-version-check torch==2.13.0
  .venv-train/bin/python -m pip install -q --disable-pip-version-check -r tools/train_torch/requirements.txt -e ".[test]" \
    --config-settings editable_mode=compat
fi
if [ "$BLENDER" = 1 ]; then
  PY311=${PYTHON311:-python3.11}
  [ -x .venv-blender/bin/python ] || "$PY311" -m venv .venv-blender
  .venv-blender/bin/python -m pip install -q --disable-pip-version-check bpy==4.5.18
fi
echo "setup done"
