#!/usr/bin/env bash
# The run's recording and the live view, read by readers we did not write:
# the `mcap` Python reader with Foxglove's stock protobuf classes
# (foxglove-schemas-protobuf) on a run folder's run.mcap (check_mcap.py),
# and the `websockets` client speaking the Foxglove WebSocket protocol to
# `mavlaunch daemon --live` during a mission (live_check.py).
#
# Installs the packages into a virtualenv under benches/peers/work/
# (git-ignored).
#
#   benches/peers/foxglove/check.sh --bin target/release/mavlaunch RUN_DIR
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
. "$here/../common.sh"
peer_bin_args 1 "$@"
[ -n "$bin" ] && [ "${#args[@]}" -eq 1 ] || { echo "usage: $0 --bin MAVLAUNCH RUN_DIR" >&2; exit 2; }
run_dir="${args[0]}"

peer_venv foxglove-venv 'mcap, foxglove_schemas_protobuf, lz4, websockets' \
  mcap==1.6.0 foxglove-schemas-protobuf==0.4.0 lz4==4.4.5 websockets==17.4
echo "== run.mcap through the stock mcap reader and Foxglove's protobuf schemas"
"$py" "$here/check_mcap.py" "$run_dir" --bin "$bin"
if [ "${FOXGLOVE_LIVE_CHECK:-1}" = 1 ]; then
  echo "== the daemon's live view through a WebSocket client (Foxglove WebSocket protocol)"
  "$py" "$here/live_check.py" --bin "$bin" --root "$root"
fi
