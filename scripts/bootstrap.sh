#!/usr/bin/env bash
# One-step set-up: creates .venv with every dependency (ROS 2 Jazzy wheels, torch CPU, smplx,
# numpy, OpenCV, mcap, rosbags, dev tools), builds the interface packages from msg_schemas/ and
# installs this project in editable mode. Quick when nothing changed (a stamp file records the
# hash of everything that goes into the environment).
# Environment: PYTHON=python3.12 to choose the interpreter (3.11 or 3.12);
#              GLAMR_VENV=/path to put the environment elsewhere.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="${GLAMR_VENV:-$ROOT/.venv}"

pick_python() {
  if [ -n "${PYTHON:-}" ]; then echo "$PYTHON"; return; fi
  for c in python3.11 python3.12 python3; do
    if command -v "$c" >/dev/null 2>&1 && "$c" -c 'import sys; sys.exit(0 if sys.version_info[:2] in ((3,11),(3,12)) else 1)'; then
      echo "$c"; return
    fi
  done
  echo "bootstrap: need Python 3.11 or 3.12 (set PYTHON=...)" >&2; exit 1
}

stamp_inputs() {
  cd "$ROOT" && cat requirements.txt requirements-dev.txt constraints.txt setup.py package.xml \
    scripts/bootstrap.sh scripts/build_msgs.sh scripts/fix_ros_cmake.py \
    $(find msg_schemas -type f | sort) | sha256sum | cut -d' ' -f1
}

STAMP="$VENV/.glamr-stamp"
WANT="$(stamp_inputs)"
# Stage I's BlazePose model files come from the mediapipe 0.10.14 wheel on PyPI (Apache-2.0),
# extracted into data_cache/blazepose and sha256-checked; instant when already there.
fetch_models() {
  "$VENV/bin/python" "$ROOT/scripts/fetch_blazepose.py" >/dev/null \
    || { echo "bootstrap: could not fetch the BlazePose model files (see above)" >&2; exit 1; }
}

if [ -f "$STAMP" ] && [ "$(cat "$STAMP")" = "$WANT" ] && [ -x "$VENV/bin/python" ]; then
  fetch_models
  exit 0
fi

PY="$(pick_python)"
echo "bootstrap: setting up $VENV with $PY (takes a few minutes the first time)"
[ -x "$VENV/bin/python" ] || "$PY" -m venv "$VENV"
pipq() { "$VENV/bin/python" -m pip install --disable-pip-version-check -q "$@" 2>&1 | grep -v "is ignored: it is neither a file nor a directory" || true; }
pipq --upgrade pip
# The requirements pin torch==2.13.0; on this project's machines the CPU build lies on disk.
# Elsewhere set PIP_EXTRA_INDEX_URL to a CPU wheel index to avoid the large CUDA build.
# constraints.txt holds the exact versions the tests last passed with (a newer numpy or mypy
# from the registry must not turn a clean clone red overnight).
pipq -r "$ROOT/requirements.txt" -r "$ROOT/requirements-dev.txt" -c "$ROOT/constraints.txt"
"$VENV/bin/python" -c "import torch, rclpy, smplx, cv2, mcap, rosbags" \
  || { echo "bootstrap: dependency install failed (see pip output above)" >&2; exit 1; }
bash "$ROOT/scripts/build_msgs.sh" "$VENV"
pipq --no-deps --no-build-isolation -e "$ROOT"
"$VENV/bin/python" -c "import glamr_core, glamr_ros" || { echo "bootstrap: project install failed" >&2; exit 1; }
fetch_models
echo "$WANT" > "$STAMP"
echo "bootstrap: done"
