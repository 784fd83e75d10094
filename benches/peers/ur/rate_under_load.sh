#!/usr/bin/env bash
# The RTDE data rate of `mavlaunch ur-sim` with both cores busy: two busy
# loops run at normal priority while (1) a raw client (rtde_rate.py)
# counts every data package arriving at its socket over 10 s, and (2) the
# stock ur-rtde 1.6.5 RTDEReceiveInterface, if stock_client.sh has
# installed it under benches/peers/work/, counts distinct timestamps over
# 10 s. Prints one line per client.
#
#   benches/peers/ur/rate_under_load.sh --bin PATH [--seconds N] [--busy N]
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(cd "$here/../../.." && pwd)"
bin="" seconds=10 busy=2
while [ $# -gt 0 ]; do
  case "$1" in
    --bin) bin="$2"; shift 2 ;;
    --seconds) seconds="$2"; shift 2 ;;
    --busy) busy="$2"; shift 2 ;;
    -h|--help) sed -n '2,9p' "$0"; exit 0 ;;
    *) echo "unknown option: $1" >&2; exit 2 ;;
  esac
done
[ -n "$bin" ] || { echo "--bin is required" >&2; exit 2; }

pids=()
cleanup() {
  for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done
  for p in "${pids[@]}"; do wait "$p" 2>/dev/null || true; done
}
trap cleanup EXIT

"$bin" ur-sim --host 127.0.0.1 > /dev/null 2>&1 &
pids+=($!)
sleep 0.5
for _ in $(seq "$busy"); do
  bash -c 'while :; do :; done' &
  pids+=($!)
done
sleep 1
echo "raw socket count ($busy busy loops): $(python3 "$here/rtde_rate.py" --host 127.0.0.1 --seconds "$seconds")"
venv="$root/benches/peers/work/ur-venv"
if [ -x "$venv/bin/python" ] && "$venv/bin/python" -c 'import rtde_receive' 2>/dev/null; then
  "$venv/bin/python" - "$seconds" <<'PY'
import sys, time
import rtde_receive
seconds = float(sys.argv[1])
r = rtde_receive.RTDEReceiveInterface("127.0.0.1", 500.0)
seen = set()
start = time.monotonic()
while time.monotonic() - start < seconds:
    seen.add(r.getTimestamp())
    time.sleep(0.0002)
r.disconnect()
print(f"stock ur-rtde 1.6.5 RTDEReceiveInterface: {len(seen) / seconds:.1f} distinct timestamps/s over {seconds:.0f} s")
PY
else
  echo "stock ur-rtde client: not installed (run benches/peers/ur/stock_client.sh once)"
fi
