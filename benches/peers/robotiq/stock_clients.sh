#!/usr/bin/env bash
# Stock Robotiq clients against `mavlaunch robotiq-sim`: pyrobotiqur 0.2.2
# over the URCap socket, and pyrobotiqgripper 3.3.x over Modbus RTU on a
# pseudo-terminal pair (made with socat; the simulator opens one end, the
# client the other) and over RTU-via-TCP. Installs the clients into a
# virtualenv under benches/peers/work/ (git-ignored); needs python3 with
# venv and socat (Debian's package socat). Loopback only.
#
#   benches/peers/robotiq/stock_clients.sh [--bin PATH]
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
. "$here/../common.sh"
peer_bin_args 0 "$@"
command -v socat >/dev/null 2>&1 || { echo "stock_clients.sh: needs socat" >&2; exit 2; }

peer_venv robotiq-venv 'pyrobotiqur, pyrobotiqgripper' \
  pyrobotiqur==0.2.2 'pyrobotiqgripper>=3.3,<3.4'
"$venv/bin/pip" list --disable-pip-version-check 2>/dev/null | grep -iE '^(pyrobotiq|pymodbus|pyserial)' || true
peer_bin

tmp=$(mktemp -d)
socat_pid=""; sim_pid=""
cleanup() {
  if [ -n "$sim_pid" ]; then kill "$sim_pid" 2>/dev/null || true; wait "$sim_pid" 2>/dev/null || true; fi
  if [ -n "$socat_pid" ]; then kill "$socat_pid" 2>/dev/null || true; wait "$socat_pid" 2>/dev/null || true; fi
  rm -rf "$tmp"
}
trap cleanup EXIT

socat pty,raw,echo=0,ignoreeof,link="$tmp/sim" pty,raw,echo=0,ignoreeof,link="$tmp/client" &
socat_pid=$!
for _ in $(seq 100); do [ -e "$tmp/sim" ] && [ -e "$tmp/client" ] && break; sleep 0.05; done

socket=127.0.0.1:63352
rtu_tcp=127.0.0.1:54321
echo "== mavlaunch robotiq-sim --socket $socket --rtu-tcp $rtu_tcp --serial <pty>"
MAVLAUNCH_LOG=info "$bin" robotiq-sim --socket "$socket" --rtu-tcp "$rtu_tcp" \
  --serial "$tmp/sim" > "$work/robotiq-sim.log" 2>&1 &
sim_pid=$!
sleep 0.5

if ! timeout 180 "$py" "$here/stock_clients.py" \
    --socket "$socket" --rtu-tcp "$rtu_tcp" --serial "$tmp/client"; then
  echo "== the simulator's log:" >&2
  tail -n 40 "$work/robotiq-sim.log" >&2
  exit 1
fi
echo "== ok: both stock Robotiq clients passed every step against the simulator"
