//! The executive on ROS 2 (`[ros2] enabled = true`): an in-test ROS 2
//! node (ros2-client, no ROS installation) subscribes to what a mission
//! publishes and calls `~/abort`, over DDS on loopback only, each test on
//! its own ROS domain and namespace. Real time (DDS has its own threads).

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use futures::StreamExt;
use mavlaunch::config::{self, Carrier};
use mavlaunch::local_run::run_local;
use mavlaunch::ros2::{latched_qos, stream_qos};
use mavlaunch::supervisor::{AbortLine, StateId};
use mavlaunch_hal::ros2::msgs::{
    DiagnosticArray, JointState, PointCloud2, PoseStamped, StringMsg, TriggerRequest,
    TriggerResponse,
};
use mavlaunch_hal::ros2::{RosNode, services_qos, start_node};
use ros2_client::{Message, MessageTypeName, Name, ServiceMapping, ServiceTypeName};
use serde_json::Value;

fn carrier(domain_id: u16, namespace: &str, allow_abort: bool) -> Carrier {
    let mut c = Carrier::builtin();
    c.ros2.enabled = true;
    c.ros2.domain_id = domain_id;
    c.ros2.namespace = namespace.to_owned();
    c.ros2.localhost_only = true;
    c.ros2.allow_abort = allow_abort;
    c
}

/// Every message of one topic, with when it came.
type Inbox<T> = Arc<Mutex<Vec<(Instant, T)>>>;

fn subscribe<T: Message + Send + Sync + 'static>(
    ros: &mut RosNode,
    topic: &str,
    package: &str,
    type_name: &str,
    qos: &ros2_client::QosProfile,
) -> (Inbox<T>, tokio::task::JoinHandle<()>) {
    let t = ros
        .node
        .create_topic(
            &Name::parse(topic).unwrap(),
            MessageTypeName::new(package, type_name),
            qos,
        )
        .unwrap();
    let sub = ros
        .node
        .create_subscription::<T>(&t, Some(qos.clone()))
        .unwrap();
    let inbox: Inbox<T> = Arc::new(Mutex::new(Vec::new()));
    let into = inbox.clone();
    let task = tokio::spawn(async move {
        let stream = sub.async_stream();
        futures::pin_mut!(stream);
        while let Some(s) = stream.next().await {
            // A sample that does not decode is a failure of the layout.
            let (msg, _) = s.expect("every message decodes");
            into.lock().unwrap().push((Instant::now(), msg));
        }
    });
    (inbox, task)
}

fn trigger_client(
    ros: &mut RosNode,
    service: &str,
) -> ros2_client::Client<TriggerRequest, TriggerResponse> {
    ros.node
        .create_client::<TriggerRequest, TriggerResponse>(
            ServiceMapping::Enhanced,
            &Name::parse(service).unwrap(),
            &ServiceTypeName::new("std_srvs", "Trigger"),
            services_qos(),
            services_qos(),
        )
        .unwrap()
}

fn states(inbox: &Inbox<StringMsg>) -> Vec<Value> {
    inbox
        .lock()
        .unwrap()
        .iter()
        .map(|(_, m)| serde_json::from_str(&m.data).expect("the state is JSON"))
        .collect()
}

/// The distinct states in the order they came.
fn state_path(states: &[Value]) -> Vec<String> {
    let mut path: Vec<String> = Vec::new();
    for s in states {
        let name = s["state_path"]
            .as_str()
            .unwrap()
            .split('/')
            .next()
            .unwrap()
            .to_owned();
        if path.last() != Some(&name) {
            path.push(name);
        }
    }
    path
}

fn lab() -> (config::Mission, mavlaunch_hal::Scene) {
    (
        config::load_mission("missions/lab-mockup.toml").unwrap(),
        config::load_scene("missions/scenes/lab-mockup.toml").unwrap(),
    )
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_mission_on_ros2_publishes_its_states_in_figure_6_order_joints_the_launch_and_the_map() {
    let ns = format!("/mavlaunch_it_{}", std::process::id());
    let mut ros = start_node(150, true, "/", "listener").unwrap();
    let (state, _t1) = subscribe::<StringMsg>(
        &mut ros,
        &format!("{ns}/state"),
        "std_msgs",
        "String",
        &latched_qos(),
    );
    let (joints, _t2) = subscribe::<JointState>(
        &mut ros,
        "/joint_states",
        "sensor_msgs",
        "JointState",
        &stream_qos(100),
    );
    let (launch, _t3) = subscribe::<PoseStamped>(
        &mut ros,
        &format!("{ns}/launch_pose"),
        "geometry_msgs",
        "PoseStamped",
        &latched_qos(),
    );
    let (map, _t4) = subscribe::<PointCloud2>(
        &mut ros,
        &format!("{ns}/map"),
        "sensor_msgs",
        "PointCloud2",
        &latched_qos(),
    );
    let (diagnostics, _t5) = subscribe::<DiagnosticArray>(
        &mut ros,
        "/diagnostics",
        "diagnostic_msgs",
        "DiagnosticArray",
        &stream_qos(10),
    );
    let dir = tempfile::tempdir().unwrap();
    let (mission, scene) = lab();
    let outcome = run_local(
        carrier(150, &ns, false),
        mission,
        scene,
        dir.path(),
        7,
        |_, _| {},
    )
    .await
    .unwrap();
    assert!(outcome.fault.is_none(), "{:?}", outcome.fault);
    tokio::time::sleep(Duration::from_millis(300)).await;

    // The states, in the order of the run's own record: Figure 6's path.
    let s = states(&state);
    let path = state_path(&s);
    let expected: Vec<String> = [
        StateId::Init,
        StateId::Navigate,
        StateId::Reconstruct,
        StateId::PlanLaunch,
        StateId::PickUp,
        StateId::ExecuteLaunch,
        StateId::Release,
        StateId::ConfirmHover,
        StateId::Scout,
        StateId::Done,
    ]
    .iter()
    .map(|s| s.name().to_owned())
    .collect();
    assert_eq!(path, expected, "{} state messages", s.len());
    let events = std::fs::read_to_string(dir.path().join("events.jsonl")).unwrap();
    let recorded: Vec<String> = events
        .lines()
        .map(|l| serde_json::from_str::<Value>(l).unwrap())
        .filter(|e| e["kind"] == "transition")
        .map(|e| e["to"].as_str().unwrap().to_owned())
        .collect();
    assert_eq!(path[1..], recorded[..], "as events.jsonl has them");
    let last = s.last().unwrap();
    assert_eq!(last["phase"], "ended");
    assert_eq!(last["mission"], "lab-mockup");
    assert!(last["custody"].is_string(), "{last}");
    assert!(
        s.iter().any(|v| v["progress"].is_number()),
        "progress is published"
    );

    // Joint states at 50 Hz or more while the mission ran, ur_description's names.
    let j = joints.lock().unwrap();
    assert!(j.len() > 100, "{} joint states", j.len());
    assert_eq!(
        j[0].1.name,
        [
            "shoulder_pan_joint",
            "shoulder_lift_joint",
            "elbow_joint",
            "wrist_1_joint",
            "wrist_2_joint",
            "wrist_3_joint"
        ]
    );
    assert!(j.iter().all(|(_, m)| m.position.len() == 6));
    let span_s = (j.last().unwrap().0 - j[0].0).as_secs_f64();
    let rate_hz = (j.len() - 1) as f64 / span_s;
    assert!(rate_hz >= 50.0, "{rate_hz:.1} Hz over {span_s:.1} s");
    let moved = j.iter().any(|(_, m)| m.position != j[0].1.position);
    assert!(moved, "the joints follow the arm");

    // The launch pose, as plan.json has it.
    let l = launch.lock().unwrap();
    assert_eq!(l.len(), 1);
    let pose = &l[0].1;
    assert_eq!(pose.header.frame_id, "world");
    let plan: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("plan.json")).unwrap())
            .unwrap();
    let xyz_m = &plan["launch"]["xyz_m"];
    let p = pose.pose.position;
    for (i, v) in [p.x, p.y, p.z].into_iter().enumerate() {
        let planned = xyz_m[i].as_f64().unwrap();
        assert!((v - planned).abs() < 1e-6, "{v} vs {planned} ({xyz_m})");
    }
    assert!(pose.pose.to_pose().is_ok(), "{pose:?}");

    // The map after each integration: xyz float32 points.
    let m = map.lock().unwrap();
    assert!(!m.is_empty());
    let cloud = &m.last().unwrap().1;
    assert!(cloud.width > 100, "{} points", cloud.width);
    assert_eq!(cloud.data.len(), cloud.width as usize * 12);
    assert_eq!(cloud.header.frame_id, "world");

    // Diagnostics: a status per device, all OK on a mission that completed.
    let d = diagnostics.lock().unwrap();
    assert!(!d.is_empty());
    let names: Vec<&str> = d[0].1.status.iter().map(|s| s.name.as_str()).collect();
    assert_eq!(
        names,
        [
            "mavlaunch: base",
            "mavlaunch: arm",
            "mavlaunch: gripper",
            "mavlaunch: camera",
            "mavlaunch: mav"
        ]
    );
    assert!(d.last().unwrap().1.status.iter().all(|s| s.level == 0));
}

/// Runs the lab mission, calling `~/abort` once the mission is in
/// `PickUp`; returns the service's answer, the run folder's events and
/// the outcome's fault.
async fn abort_during_pickup(
    domain_id: u16,
    allow: bool,
) -> (TriggerResponse, Vec<Value>, Option<String>) {
    let ns = format!("/mavlaunch_it_abort_{}_{domain_id}", std::process::id());
    let mut ros = start_node(domain_id, true, "/", "caller").unwrap();
    let client = trigger_client(&mut ros, &format!("{ns}/abort"));
    let (state, _task) = subscribe::<StringMsg>(
        &mut ros,
        &format!("{ns}/state"),
        "std_msgs",
        "String",
        &latched_qos(),
    );
    let dir = tempfile::tempdir().unwrap();
    let (mission, scene) = lab();
    let line: Arc<Mutex<Option<AbortLine>>> = Arc::new(Mutex::new(None));
    let keep = line.clone();
    let run = tokio::spawn({
        let out = dir.path().to_owned();
        async move {
            run_local(
                carrier(domain_id, &ns, allow),
                mission,
                scene,
                &out,
                7,
                move |_, l| {
                    *keep.lock().unwrap() = Some(l);
                },
            )
            .await
            .unwrap()
        }
    });
    tokio::time::timeout(Duration::from_secs(30), client.wait_for_service(&ros.node))
        .await
        .expect("the abort service is found");
    let deadline = Instant::now() + Duration::from_secs(120);
    while !states(&state).iter().any(|s| s["state"] == "pick_up") {
        assert!(Instant::now() < deadline, "never reached PickUp");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let reply = tokio::time::timeout(
        Duration::from_secs(10),
        client.async_call_service(TriggerRequest::default()),
    )
    .await
    .expect("answered in time")
    .expect("answered");
    if !reply.success {
        // Refused: the mission goes on; end it down its own line.
        tokio::time::sleep(Duration::from_millis(300)).await;
        assert!(
            !states(&state).iter().any(|s| s["state"] == "aborted"),
            "a refused abort aborted"
        );
        if let Some(l) = line.lock().unwrap().as_ref() {
            l.abort("test: end");
        }
    }
    let outcome = tokio::time::timeout(Duration::from_secs(120), run)
        .await
        .expect("the mission ends")
        .unwrap();
    let events = std::fs::read_to_string(dir.path().join("events.jsonl")).unwrap();
    let events = events
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    (reply, events, outcome.fault.map(|f| f.to_string()))
}

fn abort_reasons(events: &[Value]) -> Vec<String> {
    events
        .iter()
        .filter(|e| e["kind"] == "operator")
        .filter_map(|e| e["request"].as_str().map(str::to_owned))
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn ros2_abort_is_refused_unless_the_carrier_allows_it() {
    let (reply, events, fault) = abort_during_pickup(151, false).await;
    assert!(!reply.success);
    assert!(
        reply.message.contains("allow_abort is false"),
        "{}",
        reply.message
    );
    // Only the test's own abort reached the mission.
    let reasons = abort_reasons(&events);
    assert!(reasons.iter().all(|r| !r.contains("ROS 2")), "{reasons:?}");
    assert!(fault.is_some_and(|f| f.contains("test: end")));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn ros2_abort_when_allowed_runs_the_abort_ladder() {
    let (reply, events, fault) = abort_during_pickup(152, true).await;
    assert!(reply.success, "{}", reply.message);
    assert!(reply.message.starts_with("aborting: "), "{}", reply.message);
    let fault = fault.expect("aborted");
    assert!(fault.contains("/abort (ROS 2) from "), "{fault}");
    // The ladder ran: its plan recorded, the arm stopped first.
    let abort = events
        .iter()
        .find(|e| e["kind"] == "abort")
        .expect("the ladder's record");
    assert_eq!(abort["actions"][0], "stop the arm", "{abort}");
}

/// The daemon with `[ros2]` enabled: `~/abort` is the socket's abort,
/// journaled as the socket journals it (`operator`, `abort: <reason>`,
/// the peer), with the caller's DDS GID as the peer.
#[test]
fn the_daemons_ros2_abort_is_journaled_as_the_sockets() {
    use crate::daemon::{journal_shown, spawn_in, start, wait_run_end, wait_status};

    let ns = format!("/mavlaunch_it_daemon_{}", std::process::id());
    let dir = tempfile::tempdir().unwrap();
    let carrier = dir.path().join("carrier.toml");
    std::fs::write(
        &carrier,
        format!(
            "name = \"ros2-daemon\"\n[ros2]\nenabled = true\ndomain_id = 153\nnamespace = \"{ns}\"\nlocalhost_only = true\nallow_abort = true\n"
        ),
    )
    .unwrap();
    let d = spawn_in(dir, Some(&carrier));
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    let _enter = rt.enter();
    let mut ros = start_node(153, true, "/", "daemon_caller").unwrap();
    let client = trigger_client(&mut ros, &format!("{ns}/abort"));
    rt.block_on(async {
        tokio::time::timeout(Duration::from_secs(30), client.wait_for_service(&ros.node))
            .await
            .expect("the daemon's abort service is found");
    });
    // Nothing to abort yet: said so, and nothing recorded as done.
    let idle = rt
        .block_on(client.async_call_service(TriggerRequest::default()))
        .unwrap();
    assert!(!idle.success);
    assert!(
        idle.message
            .starts_with("nothing to abort: no mission is running"),
        "{}",
        idle.message
    );

    assert_eq!(start(&d)["ok"], true);
    wait_status(&d, "the mission", Duration::from_secs(60), |s| {
        s["phase"] == "running" && s["state"] == "navigate"
    });
    let reply = rt
        .block_on(async {
            tokio::time::timeout(
                Duration::from_secs(10),
                client.async_call_service(TriggerRequest::default()),
            )
            .await
        })
        .expect("answered in time")
        .expect("answered");
    assert!(reply.success, "{}", reply.message);
    let end = wait_run_end(&d, "the abort", Duration::from_secs(120));
    assert!(
        end["last_fault"]
            .as_str()
            .is_some_and(|f| f.contains("(ROS 2)")),
        "{end}"
    );

    let records = journal_shown(&d.state, "after the ROS 2 abort");
    let abort = records
        .iter()
        .find(|r| {
            r["kind"] == "operator" && r["request"] == format!("abort: {ns}/abort (ROS 2)").as_str()
        })
        .unwrap_or_else(|| panic!("no operator abort record: {records:?}"));
    assert!(
        abort["peer"]
            .as_str()
            .is_some_and(|p| p.starts_with("ros2 ")),
        "{abort}"
    );
    // The ladder ran: its plan, the arm stopped first.
    let ladder = records.iter().find(|r| r["kind"] == "abort").unwrap();
    assert_eq!(ladder["actions"][0], "stop the arm", "{ladder}");
    drop(client);
    drop(ros);
}
