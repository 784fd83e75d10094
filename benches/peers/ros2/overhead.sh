#!/usr/bin/env bash
# What publishing on ROS 2 costs the mission: the lab mission without its
# recordings, alternately with the paper carrier (ROS 2 off) and with a
# carrier of `[ros2] enabled = true` (on) while a stock rclpy node
# (stock_listener.py, from the virtualenv stock_peer.sh installs) subscribes
# to every topic; every run in one network namespace of its own (loopback
# with multicast, as stock_peer.sh makes it). Per run: the process's CPU
# (`/usr/bin/time`), the supervisor loop's polls (summary.json's
# `supervisor`), the ROS 2 bridge's closing line, and how busy the
# machine's cores were over the run (/proc/stat). Needs root and iproute2;
# run stock_peer.sh once first for the virtualenv.
#
#   benches/peers/ros2/overhead.sh [--bin PATH] [--pairs N]
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(cd "$here/../../.." && pwd)"
bin="$root/target/release/mavlaunch"
pairs=5
while [ $# -gt 0 ]; do
  case "$1" in
    --bin) bin="$2"; shift 2 ;;
    --pairs) pairs="$2"; shift 2 ;;
    -h|--help) sed -n '2,15p' "$0"; exit 0 ;;
    *) echo "unknown option: $1" >&2; exit 2 ;;
  esac
done
if [ "$(id -u)" != 0 ] || ! command -v ip >/dev/null 2>&1; then
  echo "overhead.sh: needs root and iproute2 (ip) for its network namespace" >&2
  exit 2
fi
py="$root/benches/peers/work/ros2-jazzy-venv/bin/python"
[ -x "$py" ] || { echo "overhead.sh: no virtualenv: run stock_peer.sh once" >&2; exit 2; }
bin="$(cd "$(dirname "$bin")" && pwd)/$(basename "$bin")"

out="$root/benches/peers/work/ros2-overhead"
rm -rf "$out"; mkdir -p "$out"
cat > "$out/carrier-on.toml" <<TOML
name = "ros2-overhead"

[ros2]
enabled = true
domain_id = 0
namespace = "/mavlaunch"
allow_abort = false
TOML

ns="mavlaunch-ovh-$$"
cleanup() {
  ip netns pids "$ns" 2>/dev/null | xargs -r kill -KILL 2>/dev/null || true
  ip netns del "$ns" 2>/dev/null || true
}
trap cleanup EXIT
. "$here/netns.sh"
make_ns

# Busy and total jiffies of all cores so far.
jiffies() { awk '/^cpu /{ print $2+$3+$4+$7+$8, $2+$3+$4+$5+$6+$7+$8 }' /proc/stat; }

one() { # name on|off
  local name="$1" mode="$2" lpid="" carrier=()
  if [ "$mode" = on ]; then
    carrier=(--carrier "$out/carrier-on.toml")
    in_ns "$py" "$here/stock_listener.py" --namespace /mavlaunch > "$out/$name-listener.log" 2>&1 &
    lpid=$!
    sleep 2 # rclpy's node up and its subscriptions discovering
  fi
  read -r b0 t0 < <(jiffies)
  set +e
  (cd "$root" && in_ns env MAVLAUNCH_LOG=info /usr/bin/time -o "$out/$name-time" -f "%U %S %e" \
    "$bin" run missions/lab-mockup.toml "${carrier[@]}" --seed 7 --no-recording \
    --out "$out/$name-run" > "$out/$name-run.log" 2>&1)
  local rc=$?
  read -r b1 t1 < <(jiffies)
  local lrc=0
  if [ -n "$lpid" ]; then wait "$lpid"; lrc=$?; fi
  set -e
  local busy
  busy="$(awk -v n="$(nproc)" -v b=$((b1 - b0)) -v t=$((t1 - t0)) 'BEGIN { printf "%.2f", n * b / t }')"
  echo "$name $mode rc=$rc listener=$lrc busy_cores=$busy $(cat "$out/$name-time")"
  echo "$name $mode $rc $lrc $busy $(cat "$out/$name-time")" >> "$out/runs.txt"
}

for i in $(seq "$pairs"); do
  # Which goes first alternates, so a drift in the machine's load falls
  # on both alike.
  if [ $((i % 2)) = 1 ]; then one "off-$i" off; one "on-$i" on
  else one "on-$i" on; one "off-$i" off; fi
done
echo "runs in $out"
