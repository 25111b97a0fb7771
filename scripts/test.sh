#!/usr/bin/env bash
# The README's test command: every test, none skipped. Makes the repository's own virtual
# environment `.venv` (never the system's Python) with the packages of tests/py/requirements.txt
# for the rosbags / rclpy / Cyclone DDS interop tests, then runs `cargo test` with it.
# Arguments go to `cargo test` (`scripts/test.sh ros_node` runs one module).
set -euo pipefail
cd "$(dirname "$0")/.."

venv=.venv
requirements=tests/py/requirements.txt
stamp="$venv/.requirements.sha256"
want=$(sha256sum "$requirements" | cut -d' ' -f1)
if [ ! -x "$venv/bin/python" ] || [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
  echo "scripts/test.sh: installing $requirements into $venv" >&2
  python3 -m venv "$venv"
  "$venv/bin/python" -m pip install --quiet --disable-pip-version-check -r "$requirements"
  echo "$want" >"$stamp"
fi
export BEVHEIGHT_PYTHON="$PWD/$venv/bin/python"

exec cargo test "$@"
