#!/usr/bin/env bash
# Our .bag reader against librealsense itself (pyrealsense2 2.54.2, the
# last release with the L515, unmodified, headless: no camera needed).
#
# 1. `mavlaunch bag-peer export` runs the lab mock-up mission on the
#    simulated carrier and writes the simulated camera's frames (z16 at
#    the L515's depth unit) with their poses, and the mission's own map.
# 2. record.py injects them, and frames of a known pattern at 640 x 480 and
#    320 x 240, into a software_device and records them with librealsense's
#    recorder (lz4 and uncompressed).
# 3. check.py plays each recording with librealsense and with our reader
#    (every pixel, intrinsics, depth scale, numbers, timestamps exactly;
#    points against librealsense's pointcloud), then maps the lab frames at
#    the exported poses and compares with the mission's map (>= 99.9 %).
#
# Installs pyrealsense2 and numpy into a virtualenv under
# benches/peers/work/ (git-ignored); needs libusb-1.0 (Debian libusb-1.0-0),
# which the wheel links against.
#
#   benches/peers/realsense/check.sh [--update-fixture] [--bin PATH]
#     --update-fixture  also copy the lab recording and its poses to
#                       missions/recordings/ (the committed test data)
#     --bin PATH        the mavlaunch binary (else a release build)
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
. "$here/../common.sh"
update=0
bin=""
while [ $# -gt 0 ]; do
  case "$1" in
    --update-fixture) update=1; shift ;;
    --bin) bin="$2"; shift 2 ;;
    -h|--help) peer_help; exit 0 ;;
    *) echo "unknown option: $1" >&2; exit 2 ;;
  esac
done

peer_venv pyrealsense2-venv 'pyrealsense2, numpy' pyrealsense2==2.54.2.5684 numpy
peer_bin

out="$(mktemp -d)"
trap 'rm -rf "$out"' EXIT
echo "== export the lab mock-up's simulated frames (seed 1)"
"$bin" bag-peer export "$root/missions/lab-mockup.toml" \
  --carrier "$root/missions/carriers/lab-mockup-bag.toml" --seed 1 --out "$out/lab"
echo "== record with librealsense"
"$py" "$here/record.py" lab "$out/lab" "$out/lab-mockup.bag" --compress
"$py" "$here/record.py" pattern 640x480 "$out/pattern-640x480.bag"
"$py" "$here/record.py" pattern 320x240 "$out/pattern-320x240.bag" --compress
echo "== librealsense's playback against ours"
"$py" "$here/check.py" "$bin" "$out/lab-mockup.bag" "$out/pattern-640x480.bag" \
  "$out/pattern-320x240.bag" --lab-frames "$out/lab" --lab-bag "$out/lab-mockup.bag"
if [ "$update" = 1 ]; then
  mkdir -p "$root/missions/recordings"
  cp "$out/lab-mockup.bag" "$root/missions/recordings/lab-mockup.bag"
  cp "$out/lab/poses.txt" "$root/missions/recordings/lab-mockup.poses.txt"
  echo "updated missions/recordings/lab-mockup.bag and its poses"
fi
