#!/usr/bin/env python3
"""A stock rclpy node watches a mavlaunch mission on ROS 2.

Run by stock_peer.sh inside its network namespace, with ROS 2 Jazzy's own
rclpy and message packages, unmodified. Subscribes to <ns>/state,
/diagnostics, /joint_states, <ns>/launch_pose and <ns>/map with the
message classes of std_msgs, diagnostic_msgs, sensor_msgs and
geometry_msgs (so every message is decoded by ROS 2's own type support),
until the mission's state says it ended, then checks what came.
With --abort-in STATE it calls <ns>/abort (std_srvs/srv/Trigger) once
the mission is in STATE and expects it to succeed. Every check raises
with a message; exit 0 only if all pass.
"""

import argparse
import json
import math
import sys
import time

import rclpy
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import JointState, PointCloud2
from std_msgs.msg import String
from std_srvs.srv import Trigger

FIGURE_6 = ["Init", "Navigate", "Reconstruct", "PlanLaunch", "PickUp",
            "ExecuteLaunch", "Release", "ConfirmHover", "Scout", "Done"]
UR_JOINTS = ["shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint",
             "wrist_1_joint", "wrist_2_joint", "wrist_3_joint"]


def check(condition, what):
    if not condition:
        raise SystemExit(f"FAIL: {what}")
    print(f"ok: {what}", flush=True)


def main():
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--namespace", default="/mavlaunch")
    parser.add_argument("--timeout-secs", type=float, default=300.0)
    parser.add_argument("--abort-in", default=None,
                        help="call <ns>/abort once the state is this (snake_case)")
    parser.add_argument("--expect-refused", action="store_true")
    args = parser.parse_args()
    ns = args.namespace.rstrip("/")

    rclpy.init()
    node = rclpy.create_node("stock_listener")
    latched = QoSProfile(depth=256, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL,
                         history=HistoryPolicy.KEEP_LAST)
    got = {"state": [], "diagnostics": [], "joint_states": [], "launch_pose": [], "map": []}
    node.create_subscription(String, f"{ns}/state",
                             lambda m: got["state"].append((time.monotonic(), m)), latched)
    node.create_subscription(DiagnosticArray, "/diagnostics",
                             lambda m: got["diagnostics"].append((time.monotonic(), m)), 10)
    node.create_subscription(JointState, "/joint_states",
                             lambda m: got["joint_states"].append((time.monotonic(), m)), 100)
    node.create_subscription(PoseStamped, f"{ns}/launch_pose",
                             lambda m: got["launch_pose"].append((time.monotonic(), m)), latched)
    node.create_subscription(PointCloud2, f"{ns}/map",
                             lambda m: got["map"].append((time.monotonic(), m)), latched)
    abort = node.create_client(Trigger, f"{ns}/abort")
    print(f"listening under {ns}", flush=True)

    deadline = time.monotonic() + args.timeout_secs
    abort_reply = None
    abort_future = None
    while time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
        states = [json.loads(m.data) for _, m in got["state"]]
        if args.abort_in and abort_future is None and any(s["state"] == args.abort_in for s in states):
            check(abort.wait_for_service(timeout_sec=10.0), f"{ns}/abort is served")
            abort_future = abort.call_async(Trigger.Request())
        if abort_future is not None and abort_reply is None and abort_future.done():
            abort_reply = abort_future.result()
            print(f"abort answered: success={abort_reply.success} message={abort_reply.message!r}",
                  flush=True)
        if states and states[-1]["phase"] == "ended" and (abort_future is None or abort_reply):
            break
    # What is still in flight.
    end = time.monotonic() + 1.0
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.05)

    states = [json.loads(m.data) for _, m in got["state"]]
    check(states, f"{len(states)} state messages decoded (std_msgs/String, JSON)")
    path = []
    for s in states:
        name = s["state_path"].split("/")[0]
        if not path or path[-1] != name:
            path.append(name)
    print("states: " + " -> ".join(path), flush=True)
    check(states[-1]["phase"] == "ended", "the last state says the mission ended")
    for key in ["mission", "state", "state_path", "custody", "progress", "last_fault"]:
        check(all(key in s for s in states), f"every state has `{key}`")
    if args.abort_in:
        check(abort_reply is not None, f"{ns}/abort answered")
        if args.expect_refused:
            check(not abort_reply.success and "allow_abort" in abort_reply.message,
                  "the abort was refused (allow_abort is false)")
            check(path == FIGURE_6, "the refused abort did not stop the mission")
        else:
            check(abort_reply.success, "the abort was accepted")
            check(path[-1] == "Aborted", "the mission ended Aborted")
            check(path[:-1] == FIGURE_6[:len(path) - 1],
                  "the states before the abort are Figure 6's, in order")
    else:
        check(path == FIGURE_6, "the states arrived in Figure 6's order")

    if not args.abort_in:
        js = got["joint_states"]
        check(len(js) > 100, f"{len(js)} joint states decoded (sensor_msgs/JointState)")
        check(all(list(m.name) == UR_JOINTS for _, m in js), "joint names are ur_description's")
        check(all(len(m.position) == 6 and all(math.isfinite(p) for p in m.position) for _, m in js),
              "six finite positions each")
        span = js[-1][0] - js[0][0]
        rate = (len(js) - 1) / span if span > 0 else 0.0
        check(rate >= 50.0, f"joint states at {rate:.1f} Hz (>= 50 Hz) over {span:.1f} s")
        lp = got["launch_pose"]
        check(len(lp) == 1, f"one launch pose decoded (geometry_msgs/PoseStamped), got {len(lp)}")
        p = lp[0][1]
        q = p.pose.orientation
        norm = math.sqrt(q.x ** 2 + q.y ** 2 + q.z ** 2 + q.w ** 2)
        check(p.header.frame_id == "world" and abs(norm - 1.0) < 1e-6,
              f"the launch pose is in `world` with a unit quaternion ({p.pose.position.x:.3f}, "
              f"{p.pose.position.y:.3f}, {p.pose.position.z:.3f})")
        mp = got["map"]
        check(mp, f"{len(mp)} map clouds decoded (sensor_msgs/PointCloud2)")
        c = mp[-1][1]
        names = [f.name for f in c.fields]
        check(names == ["x", "y", "z"] and c.point_step == 12 and len(c.data) == c.width * 12,
              f"the last map has {c.width} xyz float32 points")
    dg = got["diagnostics"]
    check(dg, f"{len(dg)} diagnostic arrays decoded (diagnostic_msgs/DiagnosticArray)")
    names = [s.name for s in dg[-1][1].status]
    check(names == [f"mavlaunch: {d}" for d in ["base", "arm", "gripper", "camera", "mav"]],
          "one status per device")
    node.destroy_node()
    rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
