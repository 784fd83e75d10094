#!/usr/bin/env bash
# The stock UR client, ur-rtde 1.6.5 from PyPI, unmodified, against
# `mavlaunch ur-sim` on loopback: RTDEReceiveInterface at 500 Hz (its ~58
# fields), the DashboardClient (power on, brake release, versions, modes,
# the unlock after an injected protective stop) and RTDEControlInterface
# (its own control script: moveJ, servoJ at 500 Hz, stopJ in an async
# moveJ, stopScript). Installs the client into a virtualenv under
# benches/peers/work/ (git-ignored); needs python3 with venv. Exits with
# the number of failed steps.
#
#   benches/peers/ur/stock_client.sh [--bin PATH]
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
. "$here/../common.sh"
peer_bin_args 0 "$@"

peer_venv ur-venv 'rtde_receive, dashboard_client' ur-rtde==1.6.5
peer_bin

sim_pid=""
cleanup() {
  if [ -n "$sim_pid" ]; then kill "$sim_pid" 2>/dev/null || true; wait "$sim_pid" 2>/dev/null || true; fi
}
trap cleanup EXIT

echo "== mavlaunch ur-sim --host 127.0.0.1 --protective-stop-at-uptime-secs 2"
MAVLAUNCH_LOG=info "$bin" ur-sim --host 127.0.0.1 --protective-stop-at-uptime-secs 2 \
  > "$work/ur-sim.log" 2>&1 &
sim_pid=$!
sleep 0.5
"$py" "$here/stock_client.py" --host 127.0.0.1
