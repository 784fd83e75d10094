#!/usr/bin/env python3
"""A stock Tello client (djitellopy) flies `mavlaunch tello-sim`.

Run by stock_client.sh, on the host side of a network namespace in which
the simulator holds the drone's own address (192.168.10.1), as a laptop
on the Tello's Wi-Fi would. Uses only djitellopy's public API; every check
raises with a message, and the script exits 0 only if all pass.
"""

import argparse
import json
import sys
import time

from djitellopy import Tello


def check(condition, what):
    if not condition:
        raise SystemExit(f"FAIL: {what}")
    print(f"ok: {what}")


def main():
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--battery-pct", type=int, required=True,
                        help="the charge the simulator was started with")
    parser.add_argument("--video-secs", type=float, default=8.0,
                        help="how long to wait for a decoded frame")
    args = parser.parse_args()

    tello = Tello()  # 192.168.10.1:8889, state on 8890, video on 11111
    tello.connect()  # `command`, then waits for a state packet
    state = tello.get_current_state()
    check(state, "connect: `command` answered and the state stream arrived")
    for field in ("pitch", "roll", "yaw", "vgx", "h", "bat", "baro", "time",
                  "agx", "agy", "agz", "templ", "temph", "tof"):
        check(field in state, f"state field `{field}` present")

    streamed = tello.get_battery()
    check(abs(streamed - args.battery_pct) <= 1,
          f"battery in the state stream is {streamed} % (started at {args.battery_pct} %)")
    queried = tello.query_battery()  # `battery?`
    check(abs(queried - args.battery_pct) <= 1,
          f"`battery?` answers {queried} (started at {args.battery_pct} %)")

    tello.takeoff()  # answered `ok` only once airborne
    time.sleep(1.0)
    height_cm = tello.get_height()
    check(height_cm > 0, f"airborne after takeoff: h = {height_cm} cm")

    tello.streamon()
    frames = tello.get_frame_read()
    deadline = time.monotonic() + args.video_secs
    shape = None
    while time.monotonic() < deadline:
        frame = frames.frame
        if frame is not None and frame.any():
            shape = frame.shape
            break
        time.sleep(0.1)
    check(shape is not None, f"a video frame decoded by PyAV: {shape}")
    frames.stop()
    tello.streamoff()

    tello.land()
    time.sleep(1.0)
    landed_cm = tello.get_height()
    check(landed_cm == 0, f"landed: h = {landed_cm} cm")
    tello.end()
    print(json.dumps({"battery_pct": args.battery_pct, "airborne_h_cm": height_cm,
                      "frame_shape": list(shape), "landed_h_cm": landed_cm}))


if __name__ == "__main__":
    sys.exit(main())
