#!/usr/bin/env bash
# One roadside camera: bevheight node with config/bevheight.param.yaml.
#   launch_scripts/single_camera.sh [PARAMS_FILE] [--ros-args -r image:=/cam0/image_raw …]
# Environment: ROS_DOMAIN_ID (default 0), ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST for
# loopback-only discovery, RUST_LOG for log levels, BEVHEIGHT (the binary, default on PATH).
set -euo pipefail
cd "$(dirname "$0")/.."
params="${1:-config/bevheight.param.yaml}"
shift || true
exec "${BEVHEIGHT:-bevheight}" node --params-file "$params" "$@"
