#!/usr/bin/env bash
# A 4-camera intersection in one process sharing one model (config/bevheight_4cam.param.yaml):
# topics north/image, east/image, … under the node namespace (default /intersection).
#   launch_scripts/intersection_4cam.sh [PARAMS_FILE] [NAMESPACE]
set -euo pipefail
cd "$(dirname "$0")/.."
params="${1:-config/bevheight_4cam.param.yaml}"
ns="${2:-/intersection}"
exec "${BEVHEIGHT:-bevheight}" node --params-file "$params" --ros-args -r "__ns:=${ns}"
