#!/usr/bin/env python3
"""Stock rclpy NavigateToPose (nav2_msgs/action/NavigateToPose) client and server.

Run by stock_peer.sh with ROS 2 Jazzy's rclpy and the nav2_msgs Python
types its rosidl generators built from NavigateToPose.action.

  client: against `mavlaunch nav2-sim` at /navigate_to_pose: a goal in
          `map` (accepted, feedback, SUCCEEDED with error_code 0) while
          /odom (nav_msgs/Odometry) shows the drive's twist and then a
          still base, a goal cancelled after its first feedback
          (CANCELED), a goal preempted by a newer one (ABORTED with an
          empty result, the newer SUCCEEDED, as Nav2's own server does),
          a goal in another frame (rejected: nav2-sim refuses it). Exit 0
          if all pass.
  server: serves /navigate_to_pose and publishes /amcl_pose
          (geometry_msgs/PoseWithCovarianceStamped, 10 Hz, frame map) and
          /odom (nav_msgs/Odometry, 20 Hz, the twist while driving) for
          our Nav2 driver: goals with |x| <= 50 m are driven in one second
          (feedback at 10 Hz, distance_remaining falling), the pose then
          the goal's; other goals are rejected; cancels honoured.
"""

import argparse
import math
import sys
import threading
import time

import rclpy
from action_msgs.msg import GoalStatus
from geometry_msgs.msg import PoseWithCovarianceStamped
from nav2_msgs.action import NavigateToPose
from nav_msgs.msg import Odometry
from rclpy.action import ActionClient, ActionServer, CancelResponse, GoalResponse
from rclpy.executors import MultiThreadedExecutor


def check(condition, what):
    if not condition:
        raise SystemExit(f"FAIL: {what}")
    print(f"ok: {what}", flush=True)


def wait(node, future, timeout, what):
    deadline = time.monotonic() + timeout
    while not future.done():
        if time.monotonic() >= deadline:
            raise SystemExit(f"FAIL: {what}: nothing within {timeout} s")
        rclpy.spin_once(node, timeout_sec=0.05)
    return future.result()


def wait_for_feedback(node, feedbacks, timeout, what):
    deadline = time.monotonic() + timeout
    while not feedbacks:
        if time.monotonic() >= deadline:
            raise SystemExit(f"FAIL: no feedback for {what}")
        rclpy.spin_once(node, timeout_sec=0.05)


def goal(x, y, frame="map"):
    g = NavigateToPose.Goal()
    g.pose.header.frame_id = frame
    g.pose.pose.position.x = x
    g.pose.pose.position.y = y
    g.pose.pose.orientation.w = 1.0
    return g


def speed(odom):
    v, w = odom.twist.twist.linear, odom.twist.twist.angular
    return math.sqrt(v.x ** 2 + v.y ** 2 + v.z ** 2), math.sqrt(w.x ** 2 + w.y ** 2 + w.z ** 2)


def client(timeout):
    node = rclpy.create_node("stock_nav2_client")
    ac = ActionClient(node, NavigateToPose, "navigate_to_pose")
    odoms, poses = [], []
    # ROS 2's default QoS (reliable, depth 10), as a stock tool subscribes.
    node.create_subscription(Odometry, "odom", odoms.append, 10)
    node.create_subscription(PoseWithCovarianceStamped, "amcl_pose", poses.append, 10)
    check(ac.wait_for_server(timeout_sec=timeout), "nav2-sim's navigate_to_pose is found")

    feedbacks = []
    handle = wait(node, ac.send_goal_async(goal(1.0, 0.5),
                                           feedback_callback=lambda f: feedbacks.append(f.feedback)),
                  timeout, "the answer to a goal")
    check(handle.accepted, "a goal in map accepted")
    result = wait(node, handle.get_result_async(), timeout, "the goal's result")
    check(result.status == GoalStatus.STATUS_SUCCEEDED and result.result.error_code == 0,
          f"SUCCEEDED, error_code {result.result.error_code}")
    check(feedbacks, f"{len(feedbacks)} feedback(s), the last {feedbacks[-1].distance_remaining:.3f} m "
          f"to go at ({feedbacks[-1].current_pose.pose.position.x:.2f}, "
          f"{feedbacks[-1].current_pose.pose.position.y:.2f})" if feedbacks else "no feedback")
    check(poses and all(p.header.frame_id == "map" for p in poses),
          f"{len(poses)} pose(s) on amcl_pose in map")
    fastest = max((speed(o)[0] for o in odoms), default=0.0)
    check(odoms and all(o.header.frame_id == "odom" and o.child_frame_id == "base_link" for o in odoms)
          and fastest > 0.1,
          f"{len(odoms)} odometry sample(s) in odom/base_link during the drive, up to {fastest:.2f} m/s")
    odoms.clear()
    deadline = time.monotonic() + 2.0
    while time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
    check(odoms and speed(odoms[-1]) == (0.0, 0.0), "the odometry still once the goal is reached")

    feedbacks = []
    handle = wait(node, ac.send_goal_async(goal(-2.0, 1.0),
                                           feedback_callback=lambda f: feedbacks.append(f.feedback)),
                  timeout, "the answer to a second goal")
    check(handle.accepted, "a second goal accepted")
    wait_for_feedback(node, feedbacks, timeout, "the second goal")
    cancel = wait(node, handle.cancel_goal_async(), timeout, "the cancel's answer")
    check(len(cancel.goals_canceling) == 1, "the cancel acknowledged for our goal")
    result = wait(node, handle.get_result_async(), timeout, "the cancelled goal's result")
    check(result.status == GoalStatus.STATUS_CANCELED, "the second goal CANCELED")

    feedbacks = []
    older = wait(node, ac.send_goal_async(goal(3.0, -1.0),
                                          feedback_callback=lambda f: feedbacks.append(f.feedback)),
                 timeout, "the answer to a goal to preempt")
    check(older.accepted, "a goal to preempt accepted")
    wait_for_feedback(node, feedbacks, timeout, "the goal to preempt")
    newer = wait(node, ac.send_goal_async(goal(0.5, 0.5)), timeout, "the answer to the newer goal")
    check(newer.accepted, "a newer goal accepted while one executes (Nav2 preempts, never refuses)")
    result = wait(node, older.get_result_async(), timeout, "the preempted goal's result")
    check(result.status == GoalStatus.STATUS_ABORTED and result.result.error_code == 0
          and result.result.error_msg == "",
          f"the older goal ABORTED with an empty result (status {result.status})")
    result = wait(node, newer.get_result_async(), timeout, "the newer goal's result")
    check(result.status == GoalStatus.STATUS_SUCCEEDED, "the newer goal SUCCEEDED")

    handle = wait(node, ac.send_goal_async(goal(1.0, 0.0, frame="odom")), timeout,
                  "the answer to a goal in odom")
    check(not handle.accepted, "a goal in odom rejected")
    node.destroy_node()
    return 0


def serve():
    node = rclpy.create_node("stock_nav2_server")
    pose_pub = node.create_publisher(PoseWithCovarianceStamped, "amcl_pose", 10)
    lock = threading.Lock()
    at = [0.0, 0.0]

    def publish_pose():
        msg = PoseWithCovarianceStamped()
        msg.header.frame_id = "map"
        msg.header.stamp = node.get_clock().now().to_msg()
        with lock:
            msg.pose.pose.position.x, msg.pose.pose.position.y = at
        msg.pose.pose.orientation.w = 1.0
        pose_pub.publish(msg)

    node.create_timer(0.1, publish_pose)
    odom_pub = node.create_publisher(Odometry, "odom", 10)
    velocity = [0.0, 0.0]

    def publish_odom():
        msg = Odometry()
        msg.header.frame_id = "odom"
        msg.header.stamp = node.get_clock().now().to_msg()
        msg.child_frame_id = "base_link"
        with lock:
            msg.pose.pose.position.x, msg.pose.pose.position.y = at
            msg.twist.twist.linear.x, msg.twist.twist.linear.y = velocity
        msg.pose.pose.orientation.w = 1.0
        odom_pub.publish(msg)

    node.create_timer(0.05, publish_odom)

    def execute(handle):
        target = handle.request.pose.pose.position
        with lock:
            start = list(at)
        steps = 10
        with lock:
            velocity[:] = [(target.x - start[0]) / (steps * 0.1), (target.y - start[1]) / (steps * 0.1)]
        for i in range(1, steps + 1):
            if handle.is_cancel_requested:
                with lock:
                    velocity[:] = [0.0, 0.0]
                handle.canceled()
                return NavigateToPose.Result()
            with lock:
                at[0] = start[0] + (target.x - start[0]) * i / steps
                at[1] = start[1] + (target.y - start[1]) * i / steps
                here = list(at)
            fb = NavigateToPose.Feedback()
            fb.current_pose.header.frame_id = "map"
            fb.current_pose.pose.position.x, fb.current_pose.pose.position.y = here
            fb.current_pose.pose.orientation.w = 1.0
            fb.distance_remaining = math.hypot(target.x - here[0], target.y - here[1])
            handle.publish_feedback(fb)
            time.sleep(0.1)
        with lock:
            velocity[:] = [0.0, 0.0]
        handle.succeed()
        return NavigateToPose.Result()

    ActionServer(
        node, NavigateToPose, "navigate_to_pose", execute_callback=execute,
        goal_callback=lambda g: GoalResponse.ACCEPT if abs(g.pose.pose.position.x) <= 50.0 else GoalResponse.REJECT,
        cancel_callback=lambda _: CancelResponse.ACCEPT)
    print("stock NavigateToPose server at /navigate_to_pose, /amcl_pose at 10 Hz, /odom at 20 Hz",
          flush=True)
    executor = MultiThreadedExecutor()
    executor.add_node(node)
    executor.spin()


def main():
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("role", choices=["server", "client"])
    parser.add_argument("--timeout-secs", type=float, default=30.0)
    args = parser.parse_args()
    rclpy.init()
    try:
        if args.role == "server":
            serve()
            return 0
        return client(args.timeout_secs)
    finally:
        if rclpy.ok():
            rclpy.shutdown()


if __name__ == "__main__":
    sys.exit(main())
