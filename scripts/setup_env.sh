#!/usr/bin/env bash
# Create .venv and install lt-warehouse with everything it needs (idempotent).
# System library: open3d needs libusb-1.0-0 (installed with apt-get when root, else a clear message).
set -euo pipefail
cd "$(dirname "$0")/.."

# PyBullet's EGL renderer (one of the two the env measures and picks from) needs libEGL and Mesa: best effort.
if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null && ! ldconfig -p 2>/dev/null | grep -q 'libEGL.so.1'; then
  echo "[setup] installing libegl1 and Mesa (optional: PyBullet's EGL renderer)"
  (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libegl1 libgl1-mesa-dri >/dev/null) \
    || echo "[setup] warning: could not install libegl1/Mesa; the env will render with TinyRenderer"
fi
if ! ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0'; then
  if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null; then
    echo "[setup] installing libusb-1.0-0 (needed by open3d)"
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libusb-1.0-0 >/dev/null
  else
    echo "[setup] error: open3d needs the system library libusb-1.0-0; install it (e.g. 'sudo apt-get install libusb-1.0-0') and rerun" >&2
    exit 1
  fi
fi

PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  echo "[setup] creating .venv"
  "$PY" -m venv .venv
fi
stamp=.venv/.lt_env_installed
pip_opts=(-q --retries 10)
# pip install, tried up to 4 times: a download cut off mid-way starts again (finished wheels come from the cache).
pip_install() {
  local attempt
  for attempt in 1 2 3 4; do
    if .venv/bin/python -m pip install "${pip_opts[@]}" "$@"; then
      return 0
    fi
    echo "[setup] pip install $* failed (attempt $attempt of 4)" >&2
    [ "$attempt" -lt 4 ] && sleep $((attempt * 15))
  done
  echo "[setup] error: could not install $* (network?); rerun scripts/setup_env.sh to resume" >&2
  return 1
}
if [ ! -f "$stamp" ] || [ setup.cfg -nt "$stamp" ]; then
  echo "[setup] installing packages into .venv (first run takes a few minutes)"
  pip_install --upgrade pip
  # Large wheels (torch, open3d) over a flaky link: let pip resume a cut download many times.
  if .venv/bin/python -m pip install --help 2>/dev/null | grep -q -- '--resume-retries'; then
    pip_opts+=(--resume-retries 30)
  fi
  # A venv made before setup.cfg asked for open3d-cpu (x86-64 Linux) holds the CUDA build: same module, so
  # it goes first.
  if [ "$(uname -s)-$(uname -m)" = Linux-x86_64 ] && .venv/bin/python -m pip show open3d >/dev/null 2>&1; then
    .venv/bin/python -m pip uninstall -y -q open3d
  fi
  # The CPU build of torch first, so stable-baselines3 does not pull a multi-GB CUDA build.
  pip_install torch==2.13.0
  pip_install -e ".[dev]"
  touch "$stamp"
fi

# numba's first compile of the kernels (about 100 s), done once here on all cores so that the demo, the tests and
# the first gym.make load them from the caches beside the sources; again after a source file changes.
warm=.venv/.lt_env_kernels_warm
if [ ! -f "$warm" ] || [ "$stamp" -nt "$warm" ] || [ -n "$(find lt_env perception -name '*.py' -newer "$warm" -print -quit)" ]; then
  echo "[setup] compiling the kernels (lt-warmup)"
  if .venv/bin/python -m lt_env.app.warmup; then
    touch "$warm"
  else
    echo "[setup] warning: lt-warmup failed; the kernels will compile on first use" >&2
  fi
fi
