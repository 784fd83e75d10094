#!/usr/bin/env bash
# A stock Tello client, djitellopy, against `mavlaunch tello-sim`.
#
# djitellopy binds the Tello's own ports (8889, 8890, 11111) on every local
# address and talks to 192.168.10.1, as on the drone's Wi-Fi. So the
# simulator runs in a network namespace of its own holding 192.168.10.1,
# joined to this host (192.168.10.2) by a veth pair, and djitellopy runs
# here unchanged. Needs root and iproute2; installs djitellopy into a
# virtualenv under benches/peers/work/ (git-ignored).
#
#   benches/peers/tello/stock_client.sh [--battery-pct N] [--bin PATH]
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
. "$here/../common.sh"
battery_pct=64
bin=""
while [ $# -gt 0 ]; do
  case "$1" in
    --battery-pct) battery_pct="$2"; shift 2 ;;
    --bin) bin="$2"; shift 2 ;;
    -h|--help) peer_help; exit 0 ;;
    *) echo "unknown option: $1" >&2; exit 2 ;;
  esac
done

need_root_and_ip stock_client.sh "the simulator's network namespace"
peer_venv djitellopy-venv djitellopy djitellopy==2.5.0
peer_bin

ns="mavlaunch-tello-$$"
host_if="mlt$$a"; sim_if="mlt$$b"
host_if="${host_if:0:15}"; sim_if="${sim_if:0:15}"
sim_pid=""
cleanup() {
  if [ -n "$sim_pid" ]; then kill "$sim_pid" 2>/dev/null || true; wait "$sim_pid" 2>/dev/null || true; fi
  ip link del "$host_if" 2>/dev/null || true
  ip netns del "$ns" 2>/dev/null || true
}
trap cleanup EXIT

ip netns add "$ns"
ip link add "$host_if" type veth peer name "$sim_if"
ip link set "$sim_if" netns "$ns"
ip addr add 192.168.10.2/24 dev "$host_if"
ip link set "$host_if" up
ip netns exec "$ns" ip link set lo up
ip netns exec "$ns" ip addr add 192.168.10.1/24 dev "$sim_if"
ip netns exec "$ns" ip link set "$sim_if" up

echo "== mavlaunch tello-sim at 192.168.10.1:8889 (its own network namespace)"
MAVLAUNCH_LOG=info ip netns exec "$ns" "$bin" tello-sim --bind 192.168.10.1:8889 \
  --battery-pct "$battery_pct" > "$work/tello-sim.log" 2>&1 &
sim_pid=$!
sleep 0.5

echo "== djitellopy: connect, state, battery?, takeoff, streamon + one decoded frame, land"
if ! timeout 120 "$py" "$here/stock_client.py" --battery-pct "$battery_pct"; then
  echo "== the simulator's log:" >&2
  tail -n 40 "$work/tello-sim.log" >&2
  exit 1
fi
echo "== ok: a stock Tello client flew the simulator"
