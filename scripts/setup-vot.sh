#!/usr/bin/env bash
# The VOT toolkit in its own venv (.venv-vot), for tests/test_vot_toolkit.py and for running ctrack
# trackers under `vot evaluate`. Not in .venv: vot-toolkit depends on opencv-python, which would
# overwrite .venv's opencv-python-headless cv2. Versions that work (README, "VOT toolkit"):
# vot-toolkit 0.7.4 (0.8.1 and 0.9.0 fail on multistart experiments), attributee 0.1.9 on Python 3.11.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3.11}
[ -x .venv-vot/bin/python ] || "$PY" -m venv .venv-vot
.venv-vot/bin/python -m pip install -q "vot-toolkit==0.7.4" "attributee==0.1.9" "vot-trax>=4.0.2,<5"
echo "setup: VOT toolkit ready (.venv-vot/bin/vot)" >&2
