#!/usr/bin/env python3
"""Stock rclpy Fibonacci action server and client (test_msgs/action/Fibonacci).

Run by stock_peer.sh against `mavlaunch ros2-peer-check`, with ROS 2
Jazzy's own rclpy and test_msgs, unmodified. Both follow one rule:
order 1..45 is accepted and computed one term per period from [0, 1],
each term published as feedback; any other order is rejected.

  server: serves /fibonacci until killed.
  client: against a server at /fibonacci: order 5 (accepted, feedback,
          the result checked), order 40 cancelled after its first
          feedback (CANCELED), order -1 (rejected). Exit 0 if all pass.
"""

import argparse
import sys
import time

import rclpy
from action_msgs.msg import GoalStatus
from rclpy.action import ActionClient, ActionServer, CancelResponse, GoalResponse
from rclpy.executors import MultiThreadedExecutor
from test_msgs.action import Fibonacci

MAX_ORDER = 45


def sequence(order):
    s = [0, 1]
    for i in range(1, order):
        s.append(s[i] + s[i - 1])
    return s


def check(condition, what):
    if not condition:
        raise SystemExit(f"FAIL: {what}")
    print(f"ok: {what}", flush=True)


def serve(period):
    node = rclpy.create_node("stock_fibonacci_server")

    def execute(goal_handle):
        full = sequence(goal_handle.request.order)
        terms = 2
        while True:
            if goal_handle.is_cancel_requested:
                goal_handle.canceled()
                return Fibonacci.Result(sequence=full[:terms])
            feedback = Fibonacci.Feedback(sequence=full[:terms])
            goal_handle.publish_feedback(feedback)
            if terms == len(full):
                break
            terms += 1
            time.sleep(period)
        goal_handle.succeed()
        return Fibonacci.Result(sequence=full)

    ActionServer(
        node, Fibonacci, "fibonacci", execute_callback=execute,
        goal_callback=lambda g: GoalResponse.ACCEPT if 1 <= g.order <= MAX_ORDER else GoalResponse.REJECT,
        cancel_callback=lambda _: CancelResponse.ACCEPT)
    print("stock Fibonacci server at /fibonacci", flush=True)
    executor = MultiThreadedExecutor()
    executor.add_node(node)
    executor.spin()


def wait(node, future, timeout, what):
    deadline = time.monotonic() + timeout
    while not future.done():
        if time.monotonic() >= deadline:
            raise SystemExit(f"FAIL: {what}: nothing within {timeout} s")
        rclpy.spin_once(node, timeout_sec=0.05)
    return future.result()


def client(timeout):
    node = rclpy.create_node("stock_fibonacci_client")
    ac = ActionClient(node, Fibonacci, "fibonacci")
    check(ac.wait_for_server(timeout_sec=timeout), "the Fibonacci server is found")

    feedbacks = []
    handle = wait(node, ac.send_goal_async(Fibonacci.Goal(order=5),
                                           feedback_callback=lambda f: feedbacks.append(f)),
                  timeout, "the answer to order 5")
    check(handle.accepted, "order 5 accepted")
    result = wait(node, handle.get_result_async(), timeout, "the result of order 5")
    check(result.status == GoalStatus.STATUS_SUCCEEDED, "order 5 SUCCEEDED")
    check(list(result.result.sequence) == sequence(5), f"result {list(result.result.sequence)}")
    check(feedbacks, f"{len(feedbacks)} feedback(s) for order 5")

    feedbacks = []
    handle = wait(node, ac.send_goal_async(Fibonacci.Goal(order=40),
                                           feedback_callback=lambda f: feedbacks.append(f)),
                  timeout, "the answer to order 40")
    check(handle.accepted, "order 40 accepted")
    deadline = time.monotonic() + timeout
    while not feedbacks:
        if time.monotonic() >= deadline:
            raise SystemExit("FAIL: no feedback for order 40")
        rclpy.spin_once(node, timeout_sec=0.05)
    print("ok: a first feedback for order 40", flush=True)
    cancel = wait(node, handle.cancel_goal_async(), timeout, "the cancel's answer")
    check(len(cancel.goals_canceling) == 1, "the cancel acknowledged for our goal")
    result = wait(node, handle.get_result_async(), timeout, "the cancelled goal's result")
    check(result.status == GoalStatus.STATUS_CANCELED,
          f"order 40 CANCELED after {len(result.result.sequence)} term(s)")

    handle = wait(node, ac.send_goal_async(Fibonacci.Goal(order=-1)), timeout,
                  "the answer to order -1")
    check(not handle.accepted, "order -1 rejected")
    node.destroy_node()
    return 0


def main():
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("role", choices=["server", "client"])
    parser.add_argument("--period-secs", type=float, default=0.1)
    parser.add_argument("--timeout-secs", type=float, default=30.0)
    args = parser.parse_args()
    rclpy.init()
    try:
        if args.role == "server":
            serve(args.period_secs)
            return 0
        return client(args.timeout_secs)
    finally:
        if rclpy.ok():
            rclpy.shutdown()


if __name__ == "__main__":
    sys.exit(main())
