//! The driver against the simulated controller on loopback, real time.

use std::net::SocketAddr;
use std::time::Duration;

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpListener;

use super::*;
use crate::ErrorKind;
use crate::arm::ur::rtde::{Package, Sender};
use crate::device::{Arm, JointTrajectory, Progress, SafetyStatus};
use crate::sim::{SimCarrier, SimWorld};

struct Rig {
    arm: UrArm,
    sim: UrSimHandle,
    world: SimWorld,
}

impl Rig {
    /// A [`swing`] of `delta_rad` over `duration_s` from where the arm is.
    async fn swing_from_here(&mut self, delta_rad: f64, duration_s: f64) -> JointTrajectory {
        let start = self.arm.state().await.expect("state").positions_rad;
        swing(start, delta_rad, duration_s)
    }

    /// Executes `t`, its progress unwatched.
    async fn execute(&mut self, t: &JointTrajectory) -> crate::Result<()> {
        self.arm.execute(t, &Progress::none()).await
    }
}

fn config_for(sim: &UrSimHandle) -> UrConfig {
    UrConfig {
        dashboard_port: sim.dashboard.port(),
        rtde_port: sim.rtde.port(),
        script_port: sim.script[0].port(),
        connect_timeout: Duration::from_secs(2),
        reconnect_attempts: 2,
        // Loopback tests share two cores with other tests: a wider
        // watchdog than the controller default keeps them deterministic.
        watchdog: Duration::from_millis(100),
        ..UrConfig::new("127.0.0.1")
    }
}

async fn simulator(faults: UrFaults, seed: u64) -> (UrSimHandle, SimWorld) {
    let carrier = SimCarrier::new(crate::sim::tests::config()).expect("carrier");
    let world = carrier.world();
    let model = UrModel::new(&carrier.arm, faults, seed);
    let sim = UrSim::bind(model, &UrSimConfig::loopback_ephemeral())
        .await
        .expect("bind")
        .spawn()
        .expect("spawn");
    (sim, world)
}

async fn rig(faults: UrFaults) -> Rig {
    let (sim, world) = simulator(faults, 7).await;
    let arm = UrArm::connect(config_for(&sim)).await.expect("connects");
    Rig { arm, sim, world }
}

/// A smooth move of every joint by `delta_rad` over `duration_s`, at 500 Hz.
fn swing(from: [f64; 6], delta_rad: f64, duration_s: f64) -> JointTrajectory {
    let n = (duration_s / 0.002).round() as usize;
    let samples = (0..=n)
        .map(|k| {
            let u = k as f64 / n as f64;
            let s = 0.5 - 0.5 * (std::f64::consts::PI * u).cos();
            std::array::from_fn(|j| from[j] + delta_rad * s * if j % 2 == 0 { 1.0 } else { -1.0 })
        })
        .collect();
    JointTrajectory::new(0.002, samples).expect("trajectory")
}

/// The set points the controller took form one unbroken, increasing run
/// that matches the trajectory sample for sample.
fn check_stream(sim: &UrSimHandle, trajectory: &JointTrajectory, first_index: usize) {
    let taken = sim.model.setpoints();
    let run = &taken[first_index..];
    assert!(
        run.len() >= trajectory.positions_rad.len(),
        "{} taken",
        run.len()
    );
    for pair in run.windows(2) {
        assert_eq!(
            pair[1].sequence,
            pair[0].sequence.wrapping_add(1),
            "sent twice or out of order"
        );
        assert!(pair[1].cycle > pair[0].cycle, "two set points in one cycle");
    }
    for (k, q) in trajectory.positions_rad.iter().enumerate() {
        let got = run[k].joints_rad;
        for j in 0..6 {
            assert!(
                (got[j] - q[j]).abs() < 1e-12,
                "sample {k} joint {j}: {} vs {}",
                got[j],
                q[j]
            );
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_trajectory_streams_one_setpoint_per_cycle_and_ends_at_its_goal() {
    let mut r = rig(UrFaults::default()).await;
    assert_eq!(r.arm.controller_version(), Some([5, 11, 6, 108_949]));
    assert_eq!(r.sim.model.program_name(), Some("mavlaunch_control"));
    let start = r.arm.state().await.expect("state").positions_rad;
    let t = swing(start, 0.3, 1.0);
    let (progress, watch) = Progress::channel();
    r.arm.execute(&t, &progress).await.expect("executes");
    assert_eq!(*watch.borrow(), 1.0);
    check_stream(&r.sim, &t, 0);
    let end = r.world.joints_rad();
    for (j, (got, want)) in end.iter().zip(t.last()).enumerate() {
        assert!((got - want).abs() <= 1e-3, "joint {j}");
    }
    // The program tracked every set point the cycle after it came.
    let state = r.arm.state().await.expect("state");
    assert_eq!(state.safety, SafetyStatus::Normal);
    assert!(!r.arm.setpoint_latencies().is_empty());
    // Each set point came within a second of the state that asked for it
    // (the bench measures it against the 2 ms cycle).
    let taken = r.sim.model.setpoints();
    assert!(
        taken[1..]
            .iter()
            .all(|s| s.lateness < Duration::from_secs(1)),
        "lateness measured"
    );
    // stop is idempotent: at rest, twice.
    r.arm.stop().await.expect("stop");
    r.arm.stop().await.expect("stop again");
    // A trajectory that does not start at the joints is refused.
    let far = swing([1.0; 6], 0.1, 0.1);
    let e = r.execute(&far).await.expect_err("refused");
    assert_eq!(e.kind(), ErrorKind::Rejected, "{e}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_protective_stop_is_a_fault_and_clears_after_five_seconds_with_the_program_resent() {
    let faults = UrFaults {
        protective_stop_after: Some(Duration::from_millis(300)),
        ..UrFaults::default()
    };
    let mut r = rig(faults).await;
    let t = r.swing_from_here(0.3, 1.0).await;
    let e = r.execute(&t).await.expect_err("stopped");
    assert_eq!(e.kind(), ErrorKind::Fault, "{e}");
    assert!(e.message().contains("protective stop"), "{e}");
    assert_eq!(r.world.safety(), SafetyStatus::ProtectiveStop);
    r.arm.stop().await.expect("stop in a protective stop");
    let e = r.arm.clear_protective_stop().await.expect_err("too soon");
    assert_eq!(e.kind(), ErrorKind::Rejected, "{e}");
    assert!(e.message().contains("5s"), "{e}");
    tokio::time::sleep(Duration::from_millis(5100)).await;
    r.arm.clear_protective_stop().await.expect("cleared");
    assert_eq!(r.world.safety(), SafetyStatus::Normal);
    // Cleared in Normal is fine.
    r.arm.clear_protective_stop().await.expect("cleared again");
    let back = r.swing_from_here(-0.1, 0.3).await;
    r.execute(&back).await.expect("moves again");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_emergency_stop_is_a_fault_and_cannot_be_cleared() {
    let faults = UrFaults {
        emergency_stop_after: Some(Duration::from_millis(200)),
        ..UrFaults::default()
    };
    let mut r = rig(faults).await;
    let t = r.swing_from_here(0.3, 1.0).await;
    let e = r.execute(&t).await.expect_err("stopped");
    assert_eq!(e.kind(), ErrorKind::Fault, "{e}");
    assert!(e.message().contains("emergency stop"), "{e}");
    r.arm
        .stop()
        .await
        .expect("stop is idempotent in an emergency stop");
    let e = r.arm.clear_protective_stop().await.expect_err("refused");
    assert_eq!(e.kind(), ErrorKind::Rejected, "{e}");
    assert_eq!(r.world.safety(), SafetyStatus::EmergencyStop);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_dropped_rtde_socket_is_disconnected_and_the_watchdog_stops_the_arm() {
    let faults = UrFaults {
        drop_rtde_after: Some(Duration::from_millis(300)),
        ..UrFaults::default()
    };
    let mut r = rig(faults).await;
    let t = r.swing_from_here(0.5, 1.0).await;
    let e = r.execute(&t).await.expect_err("dropped");
    assert_eq!(e.kind(), ErrorKind::Disconnected, "{e}");
    tokio::time::sleep(Duration::from_millis(600)).await;
    let stops = r.sim.model.stops();
    assert!(!stops.is_empty(), "the program's watchdog ran stopj");
    let before = r.world.joints_rad();
    assert!(
        r.world.joints_rad() != t.last(),
        "stopped short of the goal"
    );
    tokio::time::sleep(Duration::from_millis(100)).await;
    assert_eq!(r.world.joints_rad(), before, "the arm is still");
    // The next call reconnects with the whole setup, and nothing moves.
    let state = r.arm.state().await.expect("reconnected");
    assert!(!state.moving);
    tokio::time::sleep(Duration::from_millis(100)).await;
    assert_eq!(r.world.joints_rad(), before, "no motion resumed");
    assert_eq!(r.sim.model.program_name(), Some("mavlaunch_control"));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn dropping_a_motion_sends_stopj() {
    let mut r = rig(UrFaults::default()).await;
    let t = r.swing_from_here(0.5, 2.0).await;
    let cut = tokio::time::timeout(Duration::from_millis(400), r.execute(&t)).await;
    assert!(cut.is_err(), "cut off");
    tokio::time::sleep(Duration::from_millis(500)).await;
    let stops = r.sim.model.stops();
    assert_eq!(stops.len(), 1, "{stops:?}");
    assert_eq!(stops[0].1, r.arm.config().stop_deceleration_rad_s2);
    let q = r.world.joints_rad();
    assert!(!r.world.arm_moving());
    r.arm.stop().await.expect("stop after a drop");
    assert_eq!(r.world.joints_rad(), q);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_stop_line_sends_stopj_from_another_thread_and_ends_the_motion() {
    let mut r = rig(UrFaults::default()).await;
    let line = r.arm.stop_line().expect("the UR arm has a stop line");
    let t = r.swing_from_here(0.5, 2.0).await;
    let stopper = std::thread::spawn(move || {
        std::thread::sleep(Duration::from_millis(400));
        line.stop_now("test");
    });
    let error = r
        .execute(&t)
        .await
        .expect_err("a stopped motion does not finish");
    assert_eq!(error.kind(), ErrorKind::Cancelled, "{error}");
    stopper.join().expect("stopper");
    tokio::time::sleep(Duration::from_millis(500)).await;
    let stops = r.sim.model.stops();
    assert_eq!(stops.len(), 1, "one stopj, from the line: {stops:?}");
    assert!(!r.world.arm_moving());
    let q = r.world.joints_rad();
    tokio::time::sleep(Duration::from_millis(300)).await;
    assert_eq!(r.world.joints_rad(), q, "it holds where it stopped");
    // The arm goes on when told.
    r.arm
        .execute(&swing(q, -0.2, 0.5), &Progress::none())
        .await
        .expect("a motion after the stop");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn registers_a_fieldbus_owns_are_in_use_and_the_upper_range_works() {
    let faults = UrFaults {
        fieldbus_registers: true,
        ..UrFaults::default()
    };
    let (sim, _world) = simulator(faults, 1).await;
    let e = UrArm::connect(config_for(&sim)).await.expect_err("in use");
    assert_eq!(e.kind(), ErrorKind::Rejected, "{e}");
    assert!(
        e.message().contains("input_int_register_0") && e.message().contains("IN_USE"),
        "{e}"
    );
    assert!(e.message().contains("upper_registers"), "{e}");
    let mut upper = UrArm::connect(UrConfig {
        upper_registers: true,
        ..config_for(&sim)
    })
    .await
    .expect("upper range");
    let start = upper.state().await.expect("state").positions_rad;
    upper
        .execute(&swing(start, 0.1, 0.2), &Progress::none())
        .await
        .expect("moves");
    // A second client cannot take the registers the first holds.
    let e = UrArm::connect(UrConfig {
        upper_registers: true,
        ..config_for(&sim)
    })
    .await
    .expect_err("held by the first");
    assert!(
        e.message().contains("input_int_register_24") && e.message().contains("IN_USE"),
        "{e}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_controller_in_local_mode_is_refused_clearly() {
    let faults = UrFaults {
        local_mode: true,
        ..UrFaults::default()
    };
    let (sim, _world) = simulator(faults, 1).await;
    let e = UrArm::connect(config_for(&sim)).await.expect_err("local");
    assert_eq!(e.kind(), ErrorKind::Rejected, "{e}");
    assert!(e.message().contains("local mode"), "{e}");
}

/// Jitter: `JITTER_RUNS` seeded runs, each cycle 30 % likely to run up to
/// 1.5 ms late; no set point is taken twice, skipped or out of order.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn under_jitter_no_setpoint_is_sent_twice_or_out_of_order() {
    const JITTER_RUNS: u64 = 100;
    for seed in 0..JITTER_RUNS {
        let faults = UrFaults {
            jitter_pct: 30.0,
            jitter_max: Duration::from_micros(1500),
            ..UrFaults::default()
        };
        let (sim, world) = simulator(faults, seed).await;
        let mut arm = UrArm::connect(config_for(&sim)).await.expect("connects");
        let start = world.joints_rad();
        let before = sim.model.setpoints().len();
        let t = swing(start, 0.05 + 0.001 * seed as f64, 0.1);
        arm.execute(&t, &Progress::none())
            .await
            .unwrap_or_else(|e| panic!("seed {seed}: {e}"));
        check_stream(&sim, &t, before);
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_bad_host_and_an_unreachable_controller_are_clear_errors() {
    let e = UrArm::connect(UrConfig {
        connect_timeout: Duration::from_secs(2),
        ..UrConfig::new("no-such-host.invalid")
    })
    .await
    .expect_err("bad host");
    assert!(e.message().contains("no-such-host.invalid"), "{e}");
    // Nothing listens on a port just freed.
    let port = TcpListener::bind("127.0.0.1:0")
        .await
        .expect("bind")
        .local_addr()
        .expect("addr")
        .port();
    let e = UrArm::connect(UrConfig {
        dashboard_port: port,
        reconnect_attempts: 2,
        reconnect_backoff: Duration::from_millis(10),
        ..UrConfig::new("127.0.0.1")
    })
    .await
    .expect_err("unreachable");
    assert_eq!(e.kind(), ErrorKind::Disconnected, "{e}");
    assert!(e.message().contains("dashboard"), "{e}");
}

/// A fake RTDE server: answers the handshake as `reply` says.
async fn fake_rtde(reply: fn(Package) -> Vec<u8>) -> SocketAddr {
    let listener = TcpListener::bind("127.0.0.1:0").await.expect("bind");
    let addr = listener.local_addr().expect("addr");
    tokio::spawn(async move {
        while let Ok((mut stream, _)) = listener.accept().await {
            tokio::spawn(async move {
                loop {
                    let Ok(p) = rtde::read_package(&mut stream, Sender::Client).await else {
                        return;
                    };
                    let bytes = reply(p);
                    if stream.write_all(&bytes).await.is_err() {
                        return;
                    }
                }
            });
        }
    });
    addr
}

fn wire(p: Package) -> Vec<u8> {
    p.encode().expect("encodes")
}

fn honest(p: Package) -> Vec<u8> {
    use rtde::{Direction, SetupAnswer};
    match p {
        Package::RequestProtocolVersion { .. } => {
            wire(Package::ProtocolVersionAccepted { accepted: true })
        }
        Package::GetControllerVersion => wire(Package::ControllerVersion {
            major: 5,
            minor: 11,
            bugfix: 0,
            build: 0,
        }),
        Package::SetupOutputs { names, .. } => wire(Package::SetupReply {
            direction: Direction::Output,
            recipe_id: 1,
            answers: names
                .iter()
                .map(|n| SetupAnswer::Type(rtde::field_type(n, Direction::Output).expect("known")))
                .collect(),
        }),
        Package::SetupInputs { names } => wire(Package::SetupReply {
            direction: Direction::Input,
            recipe_id: 1,
            answers: names
                .iter()
                .map(|n| SetupAnswer::Type(rtde::field_type(n, Direction::Input).expect("known")))
                .collect(),
        }),
        Package::Start => {
            // Accepted, then a state package for recipe 2, which is not ours.
            let mut out = wire(Package::Accepted {
                kind: rtde::kind::START,
                accepted: true,
            });
            out.extend(wire(Package::Data {
                recipe_id: 2,
                payload: vec![0; 16],
            }));
            out
        }
        _ => Vec::new(),
    }
}

async fn against_fake(reply: fn(Package) -> Vec<u8>) -> crate::Error {
    let (sim, _world) = simulator(UrFaults::default(), 1).await;
    let rtde_addr = fake_rtde(reply).await;
    let r = tokio::time::timeout(
        Duration::from_secs(20),
        UrArm::connect(UrConfig {
            rtde_port: rtde_addr.port(),
            reconnect_attempts: 1,
            ..config_for(&sim)
        }),
    )
    .await
    .expect("no hang");
    r.expect_err("refused")
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn garbage_truncation_a_wrong_recipe_and_an_unknown_version_are_errors() {
    let e = against_fake(|_| b"\x00\x02Vgarbage".to_vec()).await;
    assert_eq!(e.kind(), ErrorKind::Fault, "{e}");
    assert!(
        e.message().contains("RTDE") && e.message().contains("bad package"),
        "{e}"
    );
    let e = against_fake(|_| vec![0, 9, b'V', 1]).await;
    assert!(e.message().contains("RTDE"), "{e}");
    let e = against_fake(|p| match p {
        Package::GetControllerVersion => wire(Package::ControllerVersion {
            major: 42,
            minor: 0,
            bugfix: 0,
            build: 0,
        }),
        p => honest(p),
    })
    .await;
    assert_eq!(e.kind(), ErrorKind::Rejected, "{e}");
    assert!(e.message().contains("42.0.0.0"), "{e}");
    let e = against_fake(honest).await;
    assert!(e.message().contains("recipe"), "{e}");
    let e = against_fake(|p| match p {
        Package::SetupOutputs { names, .. } => wire(Package::SetupReply {
            direction: rtde::Direction::Output,
            recipe_id: 1,
            answers: names
                .iter()
                .map(|n| {
                    if n == "safety_status_bits" {
                        rtde::SetupAnswer::NotFound
                    } else {
                        rtde::SetupAnswer::Type(
                            rtde::field_type(n, rtde::Direction::Output).expect("known"),
                        )
                    }
                })
                .collect(),
        }),
        p => honest(p),
    })
    .await;
    assert_eq!(e.kind(), ErrorKind::Rejected, "{e}");
    assert!(
        e.message().contains("safety_status_bits") && e.message().contains("NOT_FOUND"),
        "{e}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn unknown_programs_are_refused_with_a_text_message() {
    let (sim, _world) = simulator(UrFaults::default(), 1).await;
    sim.model.power_up();
    // Listen for text messages on RTDE.
    let mut rtde_stream = tokio::net::TcpStream::connect(sim.rtde)
        .await
        .expect("rtde");
    let mut script = tokio::net::TcpStream::connect(sim.script[0])
        .await
        .expect("script");
    script
        .write_all(b"def something_else():\n  movej([0,0,0,0,0,0])\nend\n")
        .await
        .expect("send");
    let message = tokio::time::timeout(Duration::from_secs(2), async {
        loop {
            match rtde::read_package(&mut rtde_stream, Sender::Controller).await {
                Ok(Package::Text { message, .. }) => return message,
                Ok(_) => {}
                Err(e) => panic!("{e}"),
            }
        }
    })
    .await
    .expect("a message");
    assert!(
        message.contains("unknown program `def something_else():` refused"),
        "{message}"
    );
    assert_eq!(sim.model.program_name(), None);
    let mut buf = [0u8; 1];
    let _ = tokio::time::timeout(Duration::from_millis(10), script.read(&mut buf)).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_watchdog_stop_left_from_an_earlier_motion_does_not_fail_the_next() {
    let mut r = rig(UrFaults::default()).await;
    // A stream that went silent: the program's watchdog stops the arm.
    r.sim.model.lock().input_int[script::input_int::COMMAND as usize] = script::command::STREAM;
    tokio::time::sleep(Duration::from_millis(300)).await;
    assert_eq!(
        r.sim.model.lock().output_int[script::output_int::STATE as usize],
        script::state::WATCHDOG_STOP
    );
    let t = r.swing_from_here(0.1, 0.2).await;
    r.execute(&t).await.expect("moves after a watchdog stop");
}

/// A "dashboard" whose greeting carries ESC and NUL bytes: refused, and
/// the greeting named with its control characters escaped, so printing
/// the error drives no terminal.
#[tokio::test]
async fn a_greeting_with_control_bytes_is_refused_escaped() {
    let listener = TcpListener::bind("127.0.0.1:0").await.expect("bind");
    let addr = listener.local_addr().expect("addr");
    tokio::spawn(async move {
        if let Ok((mut s, _)) = listener.accept().await {
            let _ = s.write_all(b"\x1b[2J\x00evil\x1b]0;title\x07\n").await;
            tokio::time::sleep(Duration::from_secs(2)).await;
        }
    });
    let e = dashboard::Dashboard::connect(addr, Duration::from_secs(2))
        .await
        .expect_err("not a dashboard");
    let shown = e.to_string();
    assert!(!shown.chars().any(char::is_control), "{shown:?}");
    assert!(shown.contains("\\u{1b}[2J\\u{0}evil"), "{shown}");
}

/// The simulator stalled (its cycle task held off the model, as when the
/// process is descheduled) catches the late cycles up, and every one of
/// them reaches an RTDE client as a data package, not only the last.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn cycles_caught_up_after_a_stall_each_reach_the_rtde_client() {
    let (sim, _world) = simulator(UrFaults::default(), 3).await;
    let mut stream = tokio::net::TcpStream::connect(sim.rtde)
        .await
        .expect("rtde");
    for p in [
        Package::RequestProtocolVersion {
            version: rtde::PROTOCOL_VERSION,
        },
        Package::SetupOutputs {
            frequency_hz: 500.0,
            names: vec!["timestamp".into()],
        },
        Package::Start,
    ] {
        stream
            .write_all(&p.encode().expect("encodes"))
            .await
            .expect("send");
    }
    let mut data = 0usize;
    let mut first_cycle = None;
    let mut stalls = 0;
    let counted = tokio::time::timeout(Duration::from_secs(10), async {
        loop {
            match rtde::read_package(&mut stream, Sender::Controller).await {
                Ok(Package::Data { .. }) => {
                    if first_cycle.is_none() {
                        // Counting from the cycle of the first package.
                        first_cycle = Some(sim.model.cycle());
                        continue;
                    }
                    data += 1;
                    // Every 100 packages, hold the model 40 ms (20 cycles).
                    if data.is_multiple_of(100) && stalls < 5 {
                        stalls += 1;
                        let model = sim.model.clone();
                        tokio::task::spawn_blocking(move || {
                            let _held = model.lock();
                            std::thread::sleep(Duration::from_millis(40));
                        });
                    }
                    if data >= 1000 {
                        return;
                    }
                }
                Ok(_) => {}
                Err(e) => panic!("{e}"),
            }
        }
    })
    .await;
    assert!(counted.is_ok(), "1,000 packages within 10 s");
    let cycles = sim.model.cycle() - first_cycle.expect("a first package");
    assert_eq!(stalls, 5);
    // A package or two may be on the way at either end; each lost burst
    // would be about 20.
    assert!(
        cycles.abs_diff(data as u64) <= 3,
        "{cycles} cycles ran, {data} packages arrived"
    );
}
