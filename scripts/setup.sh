#!/usr/bin/env bash
# Set up ctrack in ./.venv (Python 3.11). With --test: the test extras and a headless browser
# (Debian's chromium, installed with apt-get when missing; Playwright drives it, it downloads nothing).
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3.11}
command -v "$PY" >/dev/null || { echo "setup: $PY not found; ctrack needs Python 3.11" >&2; exit 1; }
# A venv whose creation was interrupted has no pip: make it again rather than fail on it.
if ! .venv/bin/python -m pip --version >/dev/null 2>&1; then rm -rf .venv && "$PY" -m venv .venv; fi
.venv/bin/python -m pip install -q --upgrade pip
if [ "${1:-}" = "--test" ]; then
  .venv/bin/python -m pip install -q -e '.[test]'
  bash scripts/setup-vot.sh  # the VOT toolkit, in its own venv, for the TraX test (issue #20)
  if [ ! -x /usr/bin/chromium ]; then
    if [ "$(id -u)" = 0 ]; then
      echo "setup: installing Debian chromium for the browser tests" >&2
      apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null
    else
      echo "setup: /usr/bin/chromium is missing; install it (sudo apt-get install chromium) for the browser tests" >&2
      exit 1
    fi
  fi
else
  .venv/bin/python -m pip install -q -e .
fi
# CT's kernels compiled ahead of time (no numba import at start-up); without a compiler ctrack JIT-compiles them.
.venv/bin/python scripts/build_kernels.py || echo "setup: CT's kernels not compiled ahead of time (see above); they are JIT-compiled" >&2
echo "setup: ready: run .venv/bin/ctrack (or . .venv/bin/activate, then ctrack)" >&2
