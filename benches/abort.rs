//! The abort latency: from an operator's abort request to the arm's stop
//! command at the HAL, while the arm executes a trajectory under the
//! supervisor's guard and the launch search keeps both cores busy on
//! blocking threads. 1,000 aborts; p50, p99 and max.
//!
//! Run: `cargo bench --bench abort`. The load runs as the supervisor runs
//! its computations, at the lowest priority. Two paths of the runner are
//! measured, 1,000 aborts each: while the arm moves (the abort channel
//! wakes `guarded`, which drops the state's future; the dropped `execute`
//! commands the stop), and while the state itself runs the launch search
//! on a `compute` thread, as PlanLaunch does (`guarded` drops it, and the
//! runner stops the arm before it records anything).
//!
//! The search the state runs is the whole region classified with paths
//! (`plan --paths`: checks 1-4 on every candidate, tens of seconds), not
//! Algorithm 1's first launch, which now ends in about as long as the
//! abort takes to arrive (1-4 ms in). Each abort asserts that the search
//! it interrupts has not finished when the abort is sent.
//!
//! `cargo bench --bench abort -- --test`: the short mode (CI), a few
//! aborts per path, no timing bound but the hold's.

#![allow(clippy::expect_used, clippy::unwrap_used)]

mod common;

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use mavlaunch::devices::sim_config;
use mavlaunch::launch::{LaunchError, LaunchSetup, classify_region};
use mavlaunch::map::Aabb;
use mavlaunch::recording::{Recording, Sample};
use mavlaunch::supervisor::context::{Heartbeat, HoldClock, compute};
use mavlaunch::supervisor::{AbortLine, Interrupt, guarded};
use mavlaunch_hal::device::{Arm, JointTrajectory, Progress};
use mavlaunch_hal::sim::{CommandLog, SimArm, SimCarrier};
use mavlaunch_hal::{Device, Pose};

/// Aborts per path; [`SHORT_ABORTS`] in the short mode.
const ABORTS: usize = 1000;
const SHORT_ABORTS: usize = 5;

fn main() {
    // `-- --test`, as criterion's benches take it: a few aborts, to show
    // that every path still ends in an abort, with no timing bound.
    let short = std::env::args().any(|a| a == "--test");
    let aborts = if short { SHORT_ABORTS } else { ABORTS };
    // Waits that bound nothing measured: generous in the short mode, where
    // the machine may be busy with anything.
    let stop_wait = Duration::from_secs(if short { 60 } else { 2 });
    let common::LabLaunch {
        carrier,
        mission,
        scene,
        map,
        setup,
    } = common::lab_launch();

    // Both cores busy with the launch search, as during PlanLaunch.
    let stop = Arc::new(AtomicBool::new(false));
    let load = common::search_on_both_cores(&setup, &stop);

    let runtime = common::two_worker_runtime();
    // `ABORT_BENCH_RECORDING=1`: a run's recording is written meanwhile
    // (the arm's joints at 1 kHz, the map every 100 ms), as during a
    // mission, to show what it takes from the abort.
    let recording_dir = tempfile::tempdir().unwrap();
    let recording = std::env::var_os("ABORT_BENCH_RECORDING").map(|_| {
        let _guard = runtime.enter();
        let r = Recording::start(recording_dir.path(), tokio::time::Instant::now(), None)
            .expect("recording");
        let tape = r.tape();
        let _ = tape.send(Sample::Setup {
            carrier: Arc::new(carrier.clone()),
            mission: mission.name.clone(),
        });
        let (map, region) = (
            Arc::new(map.clone()),
            Aabb::from_center(
                nalgebra::Point3::from(setup.world_from_l0.translation.vector),
                [0.3; 3],
            ),
        );
        let stop = stop.clone();
        let feeder = std::thread::spawn(move || {
            let mut n = 0u64;
            while !stop.load(Ordering::Relaxed) {
                tape.joints([0.001 * (n % 1000) as f64; 6]);
                if n.is_multiple_of(100) {
                    tape.map(&map, region);
                }
                n += 1;
                std::thread::sleep(Duration::from_millis(1));
            }
        });
        (r, feeder)
    });
    let (moving_us, planning_us, line_us, ros2_us) = runtime.block_on(async {
        let sim = SimCarrier::new(sim_config(&carrier, scene, Pose::identity(), 1)).expect("sim");
        let log = sim.log();
        let mut arm = sim.arm;
        let mut latencies_us = Vec::with_capacity(aborts);
        let mut planning_us = Vec::with_capacity(aborts);
        for i in 0..aborts {
            let q = arm.state().await.expect("state").positions_rad;
            let trajectory = JointTrajectory::new(0.002, vec![q; 5000]).expect("trajectory");
            let (tx, mut rx) = tokio::sync::mpsc::unbounded_channel();
            let clock = HoldClock::default();
            let heartbeat = Heartbeat::default();
            let sender = abort_later(i, tx, None);
            let work = async {
                arm.execute(&trajectory, &Progress::none())
                    .await
                    .map_err(|e| unreachable_fault(e.to_string()))
            };
            let r = guarded(work, Duration::from_secs(60), &clock, &mut rx, &heartbeat).await;
            assert!(
                matches!(r, Err(Interrupt::Abort(_))),
                "the abort ends the motion: {r:?}"
            );
            latencies_us.push(stop_latency_us(&log, sender.await.unwrap()));
            arm.stop().await.expect("stop");
            log.clear();
        }
        // The state runs the launch search itself, as PlanLaunch does.
        for i in 0..aborts {
            let (tx, mut rx) = tokio::sync::mpsc::unbounded_channel();
            let latency_us = abort_search(&setup, &mut arm, &log, &mut rx, stop_wait, |finished| {
                abort_later(i, tx, Some(finished))
            });
            planning_us.push(latency_us.await);
        }
        // The same, the abort sent as the daemon sends an operator's: down
        // the abort line, whose arm stop line stops the arm on the
        // sender's own thread.
        let mut line_us = Vec::with_capacity(aborts);
        for i in 0..aborts {
            let (line, mut rx) = AbortLine::channel(arm.stop_line().into_iter().collect());
            let latency_us = abort_search(&setup, &mut arm, &log, &mut rx, stop_wait, |finished| {
                abort_line_later(i, line, finished)
            });
            line_us.push(latency_us.await);
        }
        // The same, the abort a ROS 2 client's call of `~/abort`
        // (std_srvs/srv/Trigger) over DDS on loopback: from the call's
        // sending to the arm's stop at the HAL.
        #[cfg(feature = "ros2")]
        let ros2_us = {
            let (link, client, caller) = ros2_abort_client().await;
            let client = Arc::new(client);
            let mut ros2_us = Vec::with_capacity(aborts);
            for i in 0..aborts {
                let (line, mut rx) = AbortLine::channel(arm.stop_line().into_iter().collect());
                let target = line.clone();
                link.set_abort(Arc::new(move |_caller: &str| {
                    if target.abort("bench (ROS 2)") {
                        Ok("aborting".into())
                    } else {
                        Err(mavlaunch::ros2::NothingToAbort::no_mission())
                    }
                }));
                let latency_us =
                    abort_search(&setup, &mut arm, &log, &mut rx, stop_wait, |finished| {
                        ros2_abort_later(i, client.clone(), finished)
                    });
                ros2_us.push(latency_us.await);
                drop(line);
            }
            // The client before the node it was made on.
            drop(client);
            drop(caller);
            drop(link);
            ros2_us
        };
        #[cfg(not(feature = "ros2"))]
        let ros2_us: Vec<f64> = Vec::new();
        (latencies_us, planning_us, line_us, ros2_us)
    });
    stop.store(true, Ordering::Relaxed);
    let searches: u64 = load.into_iter().map(|h| h.join().unwrap()).sum();
    if let Some((r, feeder)) = recording {
        feeder.join().unwrap();
        println!("recording meanwhile: {}", r.finish());
    }

    println!(
        "abort latency, request to the arm's stop at the HAL, {searches} launch searches meanwhile on both cores:"
    );
    report("while the arm moves", moving_us);
    report("while the state runs the launch search", planning_us);
    report(
        "while the state runs the launch search, through the abort line",
        line_us,
    );
    if !ros2_us.is_empty() {
        report(
            "while the state runs the launch search, through ROS 2 ~/abort on loopback",
            ros2_us,
        );
    }
}

#[cfg(feature = "ros2")]
type TriggerClient = ros2_client::Client<
    mavlaunch_hal::ros2::msgs::TriggerRequest,
    mavlaunch_hal::ros2::msgs::TriggerResponse,
>;

/// The executive's ROS 2 link (abort allowed, loopback only, a domain of
/// its own) and a client of its `~/abort`, found.
#[cfg(feature = "ros2")]
async fn ros2_abort_client() -> (
    mavlaunch::ros2::Ros2Link,
    TriggerClient,
    mavlaunch_hal::ros2::RosNode,
) {
    use mavlaunch_hal::ros2::msgs::{TriggerRequest, TriggerResponse};
    let settings = mavlaunch::config::Ros2Settings {
        enabled: true,
        domain_id: 161,
        namespace: "/mavlaunch_bench".into(),
        localhost_only: true,
        allow_abort: true,
    };
    let link = mavlaunch::ros2::Ros2Link::start(&settings, true).expect("ROS 2 link");
    let mut caller = mavlaunch_hal::ros2::start_node(161, true, "/", "bench_caller").expect("node");
    let client = caller
        .node
        .create_client::<TriggerRequest, TriggerResponse>(
            ros2_client::ServiceMapping::Enhanced,
            &ros2_client::Name::parse("/mavlaunch_bench/abort").expect("name"),
            &ros2_client::ServiceTypeName::new("std_srvs", "Trigger"),
            mavlaunch_hal::ros2::services_qos(),
            mavlaunch_hal::ros2::services_qos(),
        )
        .expect("client");
    tokio::time::timeout(
        Duration::from_secs(30),
        client.wait_for_service(&caller.node),
    )
    .await
    .expect("the abort service is found");
    (link, client, caller)
}

/// As [`abort_later`], as a call of `~/abort`.
#[cfg(feature = "ros2")]
fn ros2_abort_later(
    i: usize,
    client: Arc<TriggerClient>,
    finished: Arc<AtomicBool>,
) -> tokio::task::JoinHandle<tokio::time::Instant> {
    let delay = Duration::from_micros(1000 + (i as u64 * 7919) % 3000);
    tokio::spawn(async move {
        tokio::time::sleep(delay).await;
        assert_running(&finished);
        let t0 = tokio::time::Instant::now();
        let reply = client
            .async_call_service(mavlaunch_hal::ros2::msgs::TriggerRequest::default())
            .await
            .expect("answered");
        assert!(reply.success, "{}", reply.message);
        t0
    })
}

/// Sends the `i`th abort 1-4 ms from now, after asserting that the search
/// it is meant to interrupt (`finished`, when there is one) still runs;
/// the task ends with the instant it was sent.
fn abort_later(
    i: usize,
    tx: tokio::sync::mpsc::UnboundedSender<String>,
    finished: Option<Arc<AtomicBool>>,
) -> tokio::task::JoinHandle<tokio::time::Instant> {
    let delay = Duration::from_micros(1000 + (i as u64 * 7919) % 3000);
    tokio::spawn(async move {
        tokio::time::sleep(delay).await;
        if let Some(finished) = &finished {
            assert_running(finished);
        }
        let t0 = tokio::time::Instant::now();
        tx.send("bench".to_owned()).unwrap();
        t0
    })
}

/// As [`abort_later`], down an abort line.
fn abort_line_later(
    i: usize,
    line: AbortLine,
    finished: Arc<AtomicBool>,
) -> tokio::task::JoinHandle<tokio::time::Instant> {
    let delay = Duration::from_micros(1000 + (i as u64 * 7919) % 3000);
    tokio::spawn(async move {
        tokio::time::sleep(delay).await;
        assert_running(&finished);
        let t0 = tokio::time::Instant::now();
        assert!(line.abort("bench"), "the mission listens");
        t0
    })
}

/// The search the state runs while an abort arrives, as PlanLaunch runs
/// its computations (`compute`): the whole region classified with paths,
/// which lasts tens of seconds, so that an abort 1-4 ms in interrupts it.
/// The flag is raised if the search ever ends by itself.
fn long_search(
    setup: &Arc<LaunchSetup>,
) -> (
    Arc<AtomicBool>,
    impl Future<Output = Result<bool, mavlaunch::supervisor::context::Fault>>,
) {
    let finished = Arc::new(AtomicBool::new(false));
    let (search, done) = (setup.clone(), finished.clone());
    let work = async move {
        compute(move |cancel| {
            let r = classify_region(&search.problem(), true, Some(cancel), &mut |_, _| {});
            // Cancelled is how an interrupted search ends; anything else
            // means it finished before the abort.
            if !matches!(r, Err(LaunchError::Cancelled { .. })) {
                done.store(true, Ordering::SeqCst);
            }
            r.is_ok()
        })
        .await
        .map(|(completed, _cost)| completed)
        .map_err(|e| unreachable_fault(e.to_string()))
    };
    (finished, work)
}

/// One abort of the launch search the state runs (see [`long_search`]):
/// `send` spawns the abort's sender, given the search's flag, and `aborts`
/// is where the abort arrives. Asserts that the abort ends the search,
/// stops the arm as the runner first does on an interrupt, before any
/// record, and gives the microseconds from the abort's sending to the
/// arm's stop at the HAL, with `log` cleared after.
async fn abort_search(
    setup: &Arc<LaunchSetup>,
    arm: &mut SimArm,
    log: &CommandLog,
    aborts: &mut tokio::sync::mpsc::UnboundedReceiver<String>,
    stop_wait: Duration,
    send: impl FnOnce(Arc<AtomicBool>) -> tokio::task::JoinHandle<tokio::time::Instant>,
) -> f64 {
    let clock = HoldClock::default();
    let heartbeat = Heartbeat::default();
    let (finished, work) = long_search(setup);
    let sender = send(finished);
    let r = guarded(work, Duration::from_secs(60), &clock, aborts, &heartbeat).await;
    assert!(
        matches!(r, Err(Interrupt::Abort(_))),
        "the abort ends the search: {r:?}"
    );
    tokio::time::timeout(stop_wait, arm.stop())
        .await
        .expect("in time")
        .expect("stop");
    let latency_us = stop_latency_us(log, sender.await.unwrap());
    log.clear();
    latency_us
}

/// The abort is about to be sent: the search it is to interrupt must not
/// have ended by itself.
fn assert_running(finished: &AtomicBool) {
    assert!(
        !finished.load(Ordering::SeqCst),
        "the search still runs when the abort is sent"
    );
}

/// From `t0` to the first arm stop in `log`, microseconds.
fn stop_latency_us(log: &CommandLog, t0: tokio::time::Instant) -> f64 {
    let stopped = log
        .snapshot()
        .into_iter()
        .find(|r| r.device == Device::Arm && r.command == "stop")
        .expect("a stop was commanded");
    stopped.at.saturating_duration_since(t0).as_secs_f64() * 1e6
}

fn report(what: &str, mut latencies_us: Vec<f64>) {
    latencies_us.sort_by(f64::total_cmp);
    let at = |q: f64| latencies_us[((latencies_us.len() as f64 - 1.0) * q).round() as usize];
    println!(
        "  {what}, {} aborts: p50 {:.0} µs, p99 {:.0} µs, max {:.0} µs",
        latencies_us.len(),
        at(0.5),
        at(0.99),
        latencies_us.last().copied().unwrap_or(f64::NAN)
    );
}

fn unreachable_fault(error: String) -> mavlaunch::supervisor::context::Fault {
    mavlaunch::supervisor::context::Fault {
        cause: mavlaunch::supervisor::AbortCause::DeviceFault { arm_stopped: false },
        state_path: "bench".into(),
        action: "execute".into(),
        attempt: 1,
        kind: None,
        chain: vec!["the benchmark's work failed".into(), error],
    }
}
