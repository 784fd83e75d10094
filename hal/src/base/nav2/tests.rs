//! The Nav2 base: the wire layouts pinned by golden CDR bytes, and the
//! driver against the simulated Nav2 over real DDS on loopback only
//! (each test on its own ROS domain, so tests running at once stay apart).

use std::time::Duration;

use byteorder::LittleEndian;
use ros2_client::action::{
    FeedbackMessage, GetResultResponse, GoalId, GoalStatusEnum, SendGoalRequest, SendGoalResponse,
};
use ros2_client::{ActionTypeName, Message, MessageTypeName, Name, ServiceMapping};
use serde::{Deserialize, Serialize};

use super::msgs::*;
use super::*;
use crate::device::{MobileBase, Progress};
use crate::ros2::msgs::*;
use crate::ros2::{MAX_DOMAIN_ID, RosNode, action_server_qos, sensor_qos, start_node};
use crate::sim::{SimBaseConfig, SimCarrier};
use crate::{ErrorKind, Pose};

fn encode<T: Serialize>(value: &T) -> Vec<u8> {
    cdr_encoding::to_vec::<T, LittleEndian>(value).expect("encodes")
}

fn goal_id(byte: u8) -> GoalId {
    let bytes: Vec<u8> = (0..16).map(|i| byte.wrapping_add(i)).collect();
    cdr_encoding::from_bytes::<GoalId, LittleEndian>(&bytes)
        .expect("16 bytes are a UUID")
        .0
}

fn identity_at(x: f64, y: f64) -> RosPose {
    RosPose {
        position: Point { x, y, z: 0.0 },
        orientation: RosQuaternion::default(),
    }
}

/// Little-endian bytes of an f64.
fn f64le(v: f64) -> [u8; 8] {
    v.to_le_bytes()
}

#[test]
fn the_send_goal_request_matches_jazzys_cdr_layout() {
    let request = SendGoalRequest {
        goal_id: goal_id(1),
        goal: NavigateToPoseGoal {
            pose: PoseStamped {
                header: Header {
                    stamp: Time { sec: 1, nanosec: 2 },
                    frame_id: "map".into(),
                },
                pose: identity_at(1.5, -2.0),
            },
            behavior_tree: String::new(),
        },
    };
    let mut golden: Vec<u8> = (1..=16).collect(); // goal_id
    golden.extend([1, 0, 0, 0, 2, 0, 0, 0]); // stamp
    golden.extend([4, 0, 0, 0, b'm', b'a', b'p', 0]); // frame_id, NUL counted
    golden.extend(f64le(1.5)); // offset 32: 8-aligned, no padding
    golden.extend(f64le(-2.0));
    golden.extend(f64le(0.0));
    for q in [0.0, 0.0, 0.0, 1.0] {
        golden.extend(f64le(q));
    }
    golden.extend([1, 0, 0, 0, 0]); // behavior_tree "": length 1, a NUL
    assert_eq!(golden.len(), 93);
    assert_eq!(encode(&request), golden);
    let (back, used) =
        cdr_encoding::from_bytes::<SendGoalRequest<NavigateToPoseGoal>, LittleEndian>(&golden)
            .expect("decodes");
    assert_eq!(used, golden.len());
    assert_eq!(back.goal, request.goal);
}

#[test]
fn the_result_matches_jazzys_cdr_layout() {
    let response = GetResultResponse {
        status: GoalStatusEnum::Aborted,
        result: NavigateToPoseResult {
            error_code: error_code::UNKNOWN,
            error_msg: "no path".into(),
        },
    };
    let mut golden = vec![6, 0]; // status int8 ABORTED, pad to 2
    golden.extend(9000u16.to_le_bytes()); // error_code
    golden.extend([8, 0, 0, 0]); // error_msg length, NUL counted
    golden.extend(b"no path\0");
    assert_eq!(encode(&response), golden);
    let (back, _) =
        cdr_encoding::from_bytes::<GetResultResponse<NavigateToPoseResult>, LittleEndian>(&golden)
            .expect("decodes");
    assert_eq!(back.result, response.result);
}

#[test]
fn the_feedback_matches_jazzys_cdr_layout() {
    let message = FeedbackMessage {
        goal_id: goal_id(1),
        feedback: NavigateToPoseFeedback {
            current_pose: PoseStamped {
                header: Header {
                    stamp: Time { sec: 3, nanosec: 4 },
                    frame_id: "map".into(),
                },
                pose: identity_at(0.5, 0.0),
            },
            navigation_time: RosDuration { sec: 5, nanosec: 6 },
            estimated_time_remaining: RosDuration { sec: 7, nanosec: 8 },
            number_of_recoveries: 2,
            distance_remaining: 1.25,
        },
    };
    let mut golden: Vec<u8> = (1..=16).collect();
    golden.extend([3, 0, 0, 0, 4, 0, 0, 0, 4, 0, 0, 0, b'm', b'a', b'p', 0]);
    for v in [0.5, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0] {
        golden.extend(f64le(v));
    }
    golden.extend([5, 0, 0, 0, 6, 0, 0, 0, 7, 0, 0, 0, 8, 0, 0, 0]);
    golden.extend([2, 0, 0, 0]); // int16, then pad to 4 for the float32
    golden.extend(1.25f32.to_le_bytes());
    assert_eq!(golden.len(), 112);
    assert_eq!(encode(&message), golden);
}

#[test]
fn the_pose_with_covariance_has_36_doubles_on_the_wire() {
    let msg = PoseWithCovarianceStamped {
        header: Header {
            stamp: Time::default(),
            frame_id: "map".into(),
        },
        pose: PoseWithCovariance {
            pose: identity_at(0.0, 0.0),
            covariance: [[0.0; 6]; 6],
        },
    };
    // header 16, pose 56, covariance 36 × 8
    assert_eq!(encode(&msg).len(), 16 + 56 + 288);
    // A truncated sample is an error, not a panic.
    let bytes = encode(&msg);
    assert!(
        cdr_encoding::from_bytes::<PoseWithCovarianceStamped, LittleEndian>(&bytes[..100]).is_err()
    );
}

/// `nav_msgs/Odometry` as ROS 2 Jazzy's rclpy serialises it
/// (`rclpy.serialization.serialize_message`, nav_msgs 5.3.6): stamp (1, 2),
/// frame `odom`, child `base_link`, position (1.5, −2, 0), identity
/// orientation, pose covariance[0] 0.25, twist linear.x 0.5, angular.z
/// −0.25, twist covariance[35] 0.125. The first 4 bytes are the CDR
/// encapsulation (little-endian); the padding bytes are as one run of
/// rclpy left them (not zeroed: they differ from run to run), which a
/// reader must ignore.
fn rclpy_odometry() -> Vec<u8> {
    let mut bytes = hex(
        "000100000100000002000000050000006f646f6d007f00000a000000626173655f6c696e6b00000060b63715",
    );
    for v in [1.5, -2.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.25] {
        bytes.extend(f64le(v));
    }
    bytes.extend([0; 35 * 8]); // the rest of the pose covariance
    for v in [0.5, 0.0, 0.0, 0.0, 0.0, -0.25] {
        bytes.extend(f64le(v));
    }
    bytes.extend([0; 35 * 8]);
    bytes.extend(f64le(0.125));
    bytes
}

fn hex(text: &str) -> Vec<u8> {
    (0..text.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&text[i..i + 2], 16).expect("hex"))
        .collect()
}

#[test]
fn the_odometry_matches_jazzys_cdr_layout() {
    let rclpy = rclpy_odometry();
    assert_eq!(rclpy.len(), 724, "rclpy's serialised length");
    let body = &rclpy[4..];
    let (odom, used) =
        cdr_encoding::from_bytes::<Odometry, LittleEndian>(body).expect("rclpy's bytes decode");
    assert_eq!(used, body.len());
    assert_eq!(odom.header.stamp, Time { sec: 1, nanosec: 2 });
    assert_eq!(odom.header.frame_id, "odom");
    assert_eq!(odom.child_frame_id, "base_link");
    assert_eq!(odom.pose.pose, identity_at(1.5, -2.0));
    assert_eq!(odom.pose.covariance[0][0], 0.25);
    assert_eq!(odom.twist.twist.linear.x, 0.5);
    assert_eq!(odom.twist.twist.angular.z, -0.25);
    assert_eq!(odom.twist.covariance[5][5], 0.125);
    // Ours are the same bytes, with the padding zeroed: after "odom\0"
    // (3 bytes, to align the next length) and after "base_link\0" (6
    // bytes, to align the doubles).
    let mut expected = body.to_vec();
    for i in (17..20).chain(34..40) {
        expected[i] = 0;
    }
    assert_eq!(encode(&odom), expected);
    // A truncated sample is an error, not a panic.
    assert!(cdr_encoding::from_bytes::<Odometry, LittleEndian>(&body[..300]).is_err());
}

#[test]
fn a_pose_that_is_not_one_is_refused() {
    let mut p = identity_at(f64::NAN, 0.0);
    assert_eq!(p.to_pose(), Err(PoseError::Position));
    p = identity_at(0.0, 0.0);
    p.orientation.w = 0.5;
    assert!(matches!(p.to_pose(), Err(PoseError::Orientation(_))));
    let pose = crate::pose_from_xyz_rpy([1.0, 2.0, 0.0], 0.0, 0.0, 0.7);
    let back = RosPose::from_pose(&pose).to_pose().expect("a pose");
    assert!((back.translation.vector - pose.translation.vector).norm() < 1e-12);
}

// --- over DDS, on loopback -------------------------------------------------

fn driver_config(domain_id: u16) -> Nav2Config {
    Nav2Config {
        domain_id,
        loopback_only: true,
        server_timeout: Duration::from_secs(10),
        feedback_timeout: Duration::from_secs(1),
        pose_max_age: Duration::from_millis(600),
        cancel_timeout: Duration::from_secs(2),
        ..Nav2Config::default()
    }
}

fn sim_config(domain_id: u16) -> Nav2SimConfig {
    Nav2SimConfig {
        domain_id,
        loopback_only: true,
        publish_period: Duration::from_millis(50),
        ..Nav2SimConfig::default()
    }
}

/// A simulated carrier whose base drives at 1 m/s, stopping
/// `arrival_error_m` off its goal.
fn carrier(arrival_error_m: f64) -> SimCarrier {
    let mut config = crate::sim::tests::config();
    config.base = SimBaseConfig {
        speed_m_s: 1.0,
        arrival_error_m,
        ..SimBaseConfig::default()
    };
    SimCarrier::new(config).expect("valid")
}

/// Waits (up to 3 s) for `is_moving` to read false: once our goal has
/// ended, the odometry's next samples tell.
async fn until_still(base: &mut Nav2Base) {
    base.wait_for_odometry(Duration::from_secs(10))
        .await
        .expect("odometry");
    let deadline = tokio::time::Instant::now() + Duration::from_secs(3);
    while base.is_moving().await.expect("is_moving") {
        assert!(
            tokio::time::Instant::now() < deadline,
            "still moving 3 s on"
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

fn goal(x: f64, y: f64) -> Pose {
    crate::pose_from_xyz_rpy([x, y, 0.0], 0.0, 0.0, 0.3)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_goal_is_reached_through_the_action_and_the_pose_is_the_estimate() {
    let sim = carrier(0.05);
    let world = sim.handles();
    let _nav2 = Nav2Sim::spawn(sim.base, sim_config(111)).expect("sim starts");
    let mut base = Nav2Base::connect(driver_config(111)).expect("driver starts");
    let (progress, watch) = Progress::channel();
    let reached = base
        .navigate(&goal(1.0, 0.5), &progress)
        .await
        .expect("reached");
    assert_eq!(*watch.borrow(), 1.0);
    // The pose reached is where the base is, 5 cm off the goal.
    let truth = world.world().world_from_base();
    assert!((reached.translation.vector - truth.translation.vector).norm() < 1e-6);
    let off = (reached.translation.vector.xy() - goal(1.0, 0.5).translation.vector.xy()).norm();
    assert!((off - 0.05).abs() < 1e-3, "{off}");
    until_still(&mut base).await;
    let pose = base.pose().await.expect("a fresh pose");
    assert!((pose.translation.vector - truth.translation.vector).norm() < 1e-6);
    base.stop().await.expect("stop with nothing to stop");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn dropping_navigate_cancels_the_goal_and_stop_confirms_it() {
    let sim = carrier(0.0);
    let world = sim.handles();
    let _nav2 = Nav2Sim::spawn(sim.base, sim_config(112)).expect("sim starts");
    let mut base = Nav2Base::connect(driver_config(112)).expect("driver starts");
    let (progress, mut watch) = Progress::channel();
    {
        let far = goal(-4.0, 0.0);
        let drive = base.navigate(&far, &progress);
        tokio::pin!(drive);
        tokio::select! {
            r = &mut drive => panic!("a 4 m drive ended early: {r:?}"),
            _ = watch.wait_for(|p| *p > 0.1) => {}
        }
    }
    assert!(
        base.is_moving().await.expect("is_moving"),
        "the cancel is not yet confirmed"
    );
    base.stop().await.expect("the cancel is acknowledged");
    base.stop().await.expect("stop is idempotent");
    until_still(&mut base).await;
    tokio::time::sleep(Duration::from_millis(300)).await;
    let at = world.world().world_from_base().translation.vector.x;
    assert!(at > -3.0, "the base stopped short of the goal at x = {at}");
    assert!(!world.world().base_moving());
    let stops = world.log().count(crate::Device::Base, "stop");
    assert!(stops >= 1, "{stops} stops");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_aborted_goal_is_a_fault_with_nav2s_code_and_message() {
    let sim = carrier(0.0);
    let mut config = sim_config(113);
    config.faults = Nav2SimFaults {
        abort_after: Some(Duration::from_millis(300)),
        abort_error_code: 9000,
        abort_error_msg: "controller: failed to make progress".into(),
        ..Nav2SimFaults::default()
    };
    let _nav2 = Nav2Sim::spawn(sim.base, config).expect("sim starts");
    let mut base = Nav2Base::connect(driver_config(113)).expect("driver starts");
    let e = base
        .navigate(&goal(-4.0, 0.0), &Progress::none())
        .await
        .expect_err("aborted");
    assert_eq!(e.kind(), ErrorKind::Fault);
    assert_eq!(
        e.to_string(),
        "base: fault: navigate: Nav2 aborted the goal: error 9000: controller: failed to make progress"
    );
    until_still(&mut base).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_refused_goal_is_rejected_and_a_goal_off_the_map_aborts_with_the_reason() {
    let sim = carrier(0.0);
    let mut config = sim_config(114);
    config.faults.refuse_goals = true;
    let nav2 = Nav2Sim::spawn(sim.base, config).expect("sim starts");
    let mut base = Nav2Base::connect(driver_config(114)).expect("driver starts");
    let e = base
        .navigate(&goal(1.0, 0.0), &Progress::none())
        .await
        .expect_err("refused");
    assert_eq!(e.kind(), ErrorKind::Rejected);
    assert!(e.to_string().contains("refused the goal"), "{e}");
    assert_eq!(base.active_goals(), 0);
    drop(nav2);

    let sim = carrier(0.0);
    let _nav2 = Nav2Sim::spawn(sim.base, sim_config(115)).expect("sim starts");
    let mut base = Nav2Base::connect(driver_config(115)).expect("driver starts");
    let e = base
        .navigate(&goal(50.0, 0.0), &Progress::none())
        .await
        .expect_err("outside the map");
    assert_eq!(e.kind(), ErrorKind::Fault);
    assert!(e.to_string().contains("error 9000"), "{e}");
    assert!(e.to_string().contains("outside the map"), "{e}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_lost_action_server_is_a_timeout_and_its_pose_goes_stale() {
    let sim = carrier(0.0);
    let nav2 = Nav2Sim::spawn(sim.base, sim_config(116)).expect("sim starts");
    let mut base = Nav2Base::connect(driver_config(116)).expect("driver starts");
    let (progress, mut watch) = Progress::channel();
    let started = tokio::time::Instant::now();
    let e = {
        let far = goal(-4.0, 0.0);
        let drive = base.navigate(&far, &progress);
        tokio::pin!(drive);
        tokio::select! {
            r = &mut drive => panic!("ended early: {r:?}"),
            _ = watch.wait_for(|p| *p > 0.05) => {}
        }
        drop(nav2); // the navigator's process dies
        tokio::time::timeout(Duration::from_secs(10), drive)
            .await
            .expect("no hang")
            .expect_err("lost")
    };
    assert_eq!(e.kind(), ErrorKind::Timeout);
    assert!(e.to_string().contains("no feedback"), "{e}");
    assert!(started.elapsed() < Duration::from_secs(8));
    let e = base.pose().await.expect_err("stale");
    assert_eq!(e.kind(), ErrorKind::Timeout);
    assert!(e.to_string().contains("stale"), "{e}");
    // Nobody acknowledges the cancel: stop says so, in time.
    let e = base.stop().await.expect_err("no server");
    assert_eq!(e.kind(), ErrorKind::Timeout);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn no_pose_and_malformed_poses_are_errors_that_say_so() {
    let mut base = Nav2Base::connect(driver_config(117)).expect("driver starts");
    let e = base.pose().await.expect_err("no pose yet");
    assert_eq!(e.kind(), ErrorKind::Timeout);
    assert!(e.to_string().contains("no pose on /amcl_pose yet"), "{e}");
    // No goal of ours and no odometry: whether it moves is not known.
    let e = base.is_moving().await.expect_err("no odometry yet");
    assert_eq!(e.kind(), ErrorKind::Timeout);
    assert!(
        e.to_string()
            .contains("is_moving: no odometry on /odom yet"),
        "{e}"
    );

    // A publisher whose samples are too short for the type they claim.
    #[derive(Debug, Serialize, Deserialize)]
    struct Short {
        sec: i32,
    }
    impl Message for Short {}
    let mut ros = start_node(117, true, "/", "liar").expect("node");
    let publisher = liar::<Short>(
        &mut ros,
        "/amcl_pose",
        MessageTypeName::new("geometry_msgs", "PoseWithCovarianceStamped"),
    );
    let deadline = tokio::time::Instant::now() + Duration::from_secs(10);
    loop {
        publisher.publish(Short { sec: 7 }).expect("publish");
        tokio::time::sleep(Duration::from_millis(50)).await;
        let e = base.pose().await.expect_err("still no pose");
        if heard_bad_samples(&e, "does not decode", deadline) {
            break;
        }
    }

    // Odometry whose twist is not a number is no odometry.
    let publisher = liar::<Odometry>(
        &mut ros,
        "/odom",
        MessageTypeName::new("nav_msgs", "Odometry"),
    );
    let (mut odom, _) =
        cdr_encoding::from_bytes::<Odometry, LittleEndian>(&rclpy_odometry()[4..]).expect("odom");
    odom.twist.twist.linear.y = f64::NAN;
    loop {
        publisher.publish(odom.clone()).expect("publish");
        tokio::time::sleep(Duration::from_millis(50)).await;
        let e = base.is_moving().await.expect_err("still no odometry");
        if heard_bad_samples(&e, "a twist that is not finite", deadline) {
            break;
        }
    }
}

/// A publisher on `topic` claiming `type_name`, whatever `M` really is.
fn liar<M: Message>(
    ros: &mut RosNode,
    topic: &str,
    type_name: MessageTypeName,
) -> ros2_client::Publisher<M> {
    let topic = ros
        .node
        .create_topic(&Name::parse(topic).expect("name"), type_name, &sensor_qos())
        .expect("topic");
    ros.node
        .create_publisher::<M>(&topic, Some(sensor_qos()))
        .expect("publisher")
}

/// Whether the driver's error `e` counts bad samples yet (then it must
/// give `why` as the last); fails past `deadline`.
fn heard_bad_samples(e: &crate::Error, why: &str, deadline: tokio::time::Instant) -> bool {
    if e.to_string().contains("bad sample") {
        assert!(e.to_string().contains(why), "{e}");
        return true;
    }
    assert!(
        tokio::time::Instant::now() < deadline,
        "never heard the bad samples: {e}"
    );
    false
}

type NavServer = ros2_client::action::ActionServer<
    NavigateToPoseGoal,
    NavigateToPoseResult,
    NavigateToPoseFeedback,
>;

/// A node `name` on `domain_id` with a bare `NavigateToPose` server at
/// `/navigate_to_pose`, for the tests that play a navigator that
/// misbehaves; the node goes last.
fn bare_navigator(domain_id: u16, name: &str) -> (RosNode, NavServer) {
    let mut ros = start_node(domain_id, true, "/", name).expect("node");
    let server = ros
        .node
        .create_action_server(
            ServiceMapping::Enhanced,
            &Name::parse("/navigate_to_pose").expect("name"),
            &ActionTypeName::new("nav2_msgs", "NavigateToPose"),
            action_server_qos(),
        )
        .expect("server");
    (ros, server)
}

/// Answers a goal request (`request`: its id, as received or altered)
/// with "accepted".
fn accept(server: &NavServer, request: ros2_client::RmwRequestId) {
    let _ = server.send_goal_response(
        request,
        SendGoalResponse {
            accepted: true,
            stamp: ros2_client::builtin_interfaces::Time::now(),
        },
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn feedback_for_a_goal_we_did_not_send_is_ignored_and_ends_in_a_timeout() {
    // A server that accepts our goal but only ever reports on another.
    let (_ros, server) = bare_navigator(118, "stranger");
    let stranger = tokio::spawn(async move {
        let mut answered = false;
        loop {
            if let Ok(Some((request, _goal))) = server.receive_goal() {
                accept(&server, request);
                answered = true;
            }
            if answered {
                let _ = server.send_feedback(goal_id(99), NavigateToPoseFeedback::default());
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    });
    let mut base = Nav2Base::connect(driver_config(118)).expect("driver starts");
    let e = base
        .navigate(&goal(1.0, 0.0), &Progress::none())
        .await
        .expect_err("no feedback of ours");
    stranger.abort();
    assert_eq!(e.kind(), ErrorKind::Timeout);
    assert!(e.to_string().contains("(0 received)"), "{e}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_goal_reply_for_a_goal_we_did_not_send_is_ignored_and_ends_in_a_timeout() {
    // A server that answers every goal request as if it were another
    // request (a sequence number we never used), accepting it.
    let (_ros, server) = bare_navigator(119, "impostor");
    let impostor = tokio::spawn(async move {
        let mut replies = 0u32;
        loop {
            if let Ok(Some((mut request, _goal))) = server.receive_goal() {
                request.sequence_number += 1000;
                accept(&server, request);
                replies += 1;
            }
            if replies > 0 {
                // And feedback for a goal we never sent, for good measure.
                let _ = server.send_feedback(goal_id(7), NavigateToPoseFeedback::default());
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    });
    let mut config = driver_config(119);
    config.server_timeout = Duration::from_secs(3);
    let mut base = Nav2Base::connect(config).expect("driver starts");
    let e = base
        .navigate(&goal(1.0, 0.0), &Progress::none())
        .await
        .expect_err("no answer to our goal");
    impostor.abort();
    assert_eq!(e.kind(), ErrorKind::Timeout, "{e}");
    assert!(
        e.to_string()
            .contains("did not answer the goal within 3.0 s"),
        "{e}"
    );
    // Its cancel is sent, and the goal stays listed for `stop` to confirm.
    assert_eq!(base.active_goals(), 1);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_base_that_another_client_drives_reads_as_moving_from_its_odometry() {
    let sim = carrier(0.0);
    let _nav2 = Nav2Sim::spawn(sim.base, sim_config(120)).expect("sim starts");
    let mut other = Nav2Base::connect(driver_config(120)).expect("the other client");
    let mut base = Nav2Base::connect(driver_config(120)).expect("driver starts");
    other
        .wait_for_pose(Duration::from_secs(10))
        .await
        .expect("a pose");
    base.wait_for_odometry(Duration::from_secs(10))
        .await
        .expect("odometry");
    until_still(&mut base).await;
    let (progress, mut watch) = Progress::channel();
    let drive = tokio::spawn(async move {
        let r = other.navigate(&goal(-3.0, 0.0), &progress).await;
        (other, r)
    });
    watch.wait_for(|p| *p > 0.1).await.expect("progress");
    assert_eq!(base.active_goals(), 0, "no goal of ours");
    let deadline = tokio::time::Instant::now() + Duration::from_secs(3);
    while !base.is_moving().await.expect("fresh odometry") {
        assert!(
            tokio::time::Instant::now() < deadline,
            "the odometry never showed the drive"
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let (_other, reached) = drive.await.expect("the drive's task");
    reached.expect("the other client's goal reached");
    until_still(&mut base).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_newer_goal_preempts_ours_as_nav2_does_and_we_say_so() {
    let sim = carrier(0.0);
    let world = sim.handles();
    let _nav2 = Nav2Sim::spawn(sim.base, sim_config(121)).expect("sim starts");
    let mut ours = Nav2Base::connect(driver_config(121)).expect("driver starts");
    let mut theirs = Nav2Base::connect(driver_config(121)).expect("another client");
    let (progress, mut watch) = Progress::channel();
    let drive = tokio::spawn(async move {
        let r = ours.navigate(&goal(-4.0, 0.0), &progress).await;
        (ours, r)
    });
    watch.wait_for(|p| *p > 0.1).await.expect("progress");
    // Another client's goal is accepted, not refused: the base turns to it.
    let reached = theirs
        .navigate(&goal(1.0, 1.0), &Progress::none())
        .await
        .expect("the newer goal is reached");
    assert!(
        (reached.translation.vector.xy() - goal(1.0, 1.0).translation.vector.xy()).norm() < 1e-3
    );
    let (ours, r) = drive.await.expect("our drive's task");
    let e = r.expect_err("preempted");
    assert_eq!(e.kind(), ErrorKind::Fault);
    assert!(e.to_string().contains("preempted"), "{e}");
    assert_eq!(ours.active_goals(), 0);
    let at = world.world().world_from_base().translation.vector;
    assert!((at.xy() - goal(1.0, 1.0).translation.vector.xy()).norm() < 1e-3);
}

#[test]
fn a_domain_id_out_of_range_is_refused_before_any_traffic() {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .expect("runtime");
    let e = rt
        .block_on(async { Nav2Base::connect(driver_config(MAX_DOMAIN_ID + 1)).map(|_| ()) })
        .expect_err("out of range");
    assert_eq!(e.kind(), ErrorKind::Rejected);
    let chain = format!(
        "{e}: {}",
        std::error::Error::source(&e)
            .map(ToString::to_string)
            .unwrap_or_default()
    );
    assert!(
        chain.contains("ROS domain id 233 is out of range: 0 to 232"),
        "{chain}"
    );
}
