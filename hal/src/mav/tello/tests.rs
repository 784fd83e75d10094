//! The driver against the simulator on loopback.

use std::io::Write;
use std::net::SocketAddr;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use nalgebra::Vector3;
use tokio::sync::watch;
use tokio::time::Instant;

use super::sim::{VIDEO_CLIP, VIDEO_CLIP_FRAMES, VIDEO_DATAGRAM_LEN, is_motion};
use super::*;
use crate::device::Mav;
use crate::types::error::ErrorKind;

fn loopback() -> SocketAddr {
    SocketAddr::from(([127, 0, 0, 1], 0))
}

fn driver_config() -> TelloConfig {
    TelloConfig {
        drone_addr: loopback(),
        command_bind: loopback(),
        state_bind: loopback(),
        video_bind: loopback(),
        ..TelloConfig::default()
    }
}

async fn rig(
    config: TelloConfig,
    sim: TelloSimConfig,
    grip: Option<Grip>,
) -> (TelloDriver, TelloSimHandle) {
    let mut driver = TelloDriver::bind(config).await.unwrap();
    let sim = TelloSim::spawn(
        TelloSimConfig {
            bind: loopback(),
            state_port: driver.state_port(),
            video_port: driver.video_port(),
            ..sim
        },
        grip,
    )
    .await
    .unwrap();
    driver.set_drone_addr(sim.addr());
    (driver, sim)
}

/// Every motion string in `executed` appears at most once (the sequences
/// below send each at most once).
fn assert_no_motion_twice(sim: &TelloSimHandle, seed: u64) {
    let executed = sim.executed();
    let motions: Vec<&str> = executed
        .iter()
        .map(|e| e.command.as_str())
        .filter(|c| is_motion(c.split_whitespace().next().unwrap_or("")))
        .collect();
    for (i, a) in motions.iter().enumerate() {
        assert!(
            !motions[i + 1..].contains(a),
            "seed {seed}: `{a}` executed twice: {motions:?}"
        );
    }
}

#[tokio::test(start_paused = true)]
async fn a_clean_flight() {
    let (mut driver, sim) = rig(driver_config(), TelloSimConfig::default(), None).await;
    driver.connect().await.unwrap();
    assert!(driver.link_alive());
    assert_eq!(driver.battery_pct().await.unwrap(), 87);
    driver.takeoff().await.unwrap();
    assert!(sim.state().flying && sim.state().motors_on);
    let t = driver.telemetry().borrow().unwrap();
    assert!(t.motors_running);
    assert!((sim.state().height_m - 0.8).abs() < 1e-9);
    assert!(t.height_m > 0.7, "{t:?}");
    driver
        .move_by(Vector3::new(0.5, 0.0, 0.3), 0.5)
        .await
        .unwrap();
    driver.rotate(-std::f64::consts::FRAC_PI_2).await.unwrap();
    driver.keep_alive().await.unwrap();
    driver.land().await.unwrap();
    assert!(!sim.state().motors_on);
    assert!(!driver.telemetry().borrow().unwrap().motors_running);
    let commands: Vec<String> = sim.executed().into_iter().map(|e| e.command).collect();
    assert_eq!(
        commands,
        [
            "command",
            "battery?",
            "takeoff",
            "go 50 0 30 50",
            "cw 90",
            "command",
            "land"
        ]
    );
    // Out of the SDK's range: refused here, nothing sent.
    let short = driver.move_by(Vector3::new(0.1, 0.0, 0.0), 0.5).await;
    assert_eq!(short.unwrap_err().kind(), ErrorKind::Rejected);
    // Motion on the ground: the drone refuses.
    let grounded = driver.move_by(Vector3::new(0.5, 0.0, 0.0), 0.5).await;
    assert_eq!(grounded.unwrap_err().kind(), ErrorKind::Rejected);
    let c = driver.counters();
    assert!(c.state_datagrams > 50 && c.parse_errors == 0 && c.foreign_datagrams == 0);
}

#[tokio::test(start_paused = true)]
async fn takeoff_twice_is_refused_and_commands_during_a_motion_are_ignored() {
    let (mut driver, sim) = rig(driver_config(), TelloSimConfig::default(), None).await;
    driver.connect().await.unwrap();
    driver.takeoff().await.unwrap();
    assert_eq!(
        driver.takeoff().await.unwrap_err().kind(),
        ErrorKind::Rejected
    );
    // Make the simulator busy, then send a go it must ignore.
    let socket = tokio::net::UdpSocket::bind(loopback()).await.unwrap();
    socket.send_to(b"up 100", sim.addr()).await.unwrap();
    tokio::time::sleep(Duration::from_millis(100)).await;
    assert!(sim.state().busy);
    let moved = driver.move_by(Vector3::new(0.5, 0.0, 0.0), 0.5).await;
    assert_eq!(moved.unwrap_err().kind(), ErrorKind::Timeout);
    assert_eq!(sim.counters().ignored_busy, 1);
    driver.land().await.unwrap();
}

#[tokio::test(start_paused = true)]
async fn a_launch_from_the_gripper_follows_the_takeoff_model() {
    let (held_tx, held_rx) = watch::channel(true);
    let (mut driver, sim) = rig(
        driver_config(),
        TelloSimConfig::default(),
        Some(Grip::at_height(held_rx, 1.0)),
    )
    .await;
    driver.connect().await.unwrap();
    let sim = Arc::new(sim);
    let watcher = {
        let sim = Arc::clone(&sim);
        tokio::spawn(async move {
            tokio::time::sleep(Duration::from_secs(2)).await;
            let s = sim.state();
            assert!(s.motors_on && s.held && s.height_m == 0.0, "{s:?}");
            held_tx.send_replace(false);
            let released = Instant::now();
            let mut lowest = 0.0_f64;
            while sim.state().busy {
                lowest = lowest.min(sim.state().height_m);
                tokio::time::sleep(Duration::from_millis(5)).await;
            }
            (released, lowest)
        })
    };
    driver.takeoff().await.unwrap();
    let (released, lowest) = watcher.await.unwrap();
    let prediction = crate::predict_takeoff(&crate::TakeoffParams {
        thrust_delay_secs: 0.0,
        ..crate::TakeoffParams::default()
    })
    .unwrap();
    assert!(released.elapsed().as_secs_f64() >= prediction.settle_time_s);
    assert!(lowest < -0.5 * prediction.dip_m, "dip {lowest}");
    let s = sim.state();
    assert!(
        s.flying && s.motors_on && !s.held && s.height_m.abs() < 0.05,
        "{s:?}"
    );
    driver.land().await.unwrap();
    assert!((sim.state().height_m + 1.0).abs() < 1e-9);
}

/// The grip's height is asked when the drone takes off in the hand, not
/// when the simulator starts: the arm carries it to the launch pose first.
#[tokio::test(start_paused = true)]
async fn a_takeoff_in_the_hand_starts_as_high_as_the_grip_is_then() {
    use std::sync::atomic::{AtomicU64, Ordering};
    let (held_tx, held_rx) = watch::channel(true);
    let height_mm = Arc::new(AtomicU64::new(300));
    let grip = {
        let h = Arc::clone(&height_mm);
        Grip::new(held_rx, move || h.load(Ordering::Relaxed) as f64 / 1000.0)
    };
    let (mut driver, sim) = rig(driver_config(), TelloSimConfig::default(), Some(grip)).await;
    driver.connect().await.unwrap();
    // The arm lifts the drone from its dock to the launch pose.
    height_mm.store(1370, Ordering::Relaxed);
    let sim = Arc::new(sim);
    let release = {
        let sim = Arc::clone(&sim);
        tokio::spawn(async move {
            tokio::time::sleep(Duration::from_secs(1)).await;
            let s = sim.state();
            assert!(
                s.held && (s.ground_clearance_m - 1.37).abs() < 1e-9,
                "{s:?}"
            );
            held_tx.send_replace(false);
        })
    };
    driver.takeoff().await.unwrap();
    release.await.unwrap();
    driver.land().await.unwrap();
    let s = sim.state();
    assert!(
        (s.height_m + 1.37).abs() < 1e-9 && s.ground_clearance_m.abs() < 1e-9,
        "landed on the ground 1.37 m below the release: {s:?}"
    );
}

#[tokio::test(start_paused = true)]
async fn emergency_stops_the_motors_though_the_drone_never_answers() {
    let (mut driver, sim) = flying(FaultConfig {
        emergency_reply_prob: 0.0,
        ..FaultConfig::default()
    })
    .await;
    driver.emergency().await.unwrap();
    assert!(!sim.state().motors_on);
    assert!(!driver.telemetry().borrow().unwrap().motors_running);
}

#[tokio::test(start_paused = true)]
async fn a_lost_link_fails_commands_quickly() {
    let (mut driver, _sim) = flying(FaultConfig {
        link_loss_after_s: Some(5.0),
        ..FaultConfig::default()
    })
    .await;
    // The link goes in the middle of the move.
    tokio::time::sleep(Duration::from_secs(3)).await;
    let start = Instant::now();
    let moved = driver.move_by(Vector3::new(1.0, 0.0, 0.0), 0.2).await;
    assert_eq!(moved.unwrap_err().kind(), ErrorKind::Disconnected);
    assert!(start.elapsed() < Duration::from_secs(4));
    assert!(!driver.link_alive());
    let start = Instant::now();
    assert_eq!(
        driver.battery_pct().await.unwrap_err().kind(),
        ErrorKind::Disconnected
    );
    assert_eq!(
        driver.land().await.unwrap_err().kind(),
        ErrorKind::Disconnected
    );
    assert!(start.elapsed() < Duration::from_millis(10));
    let start = Instant::now();
    assert_eq!(
        driver.emergency().await.unwrap_err().kind(),
        ErrorKind::Disconnected
    );
    assert!(start.elapsed() <= driver.config().emergency_timeout + Duration::from_millis(500));
}

#[tokio::test(start_paused = true)]
async fn state_from_another_ip_is_dropped_and_garbage_counted() {
    let (mut driver, _sim) = rig(driver_config(), TelloSimConfig::default(), None).await;
    driver.connect().await.unwrap();
    let socket = tokio::net::UdpSocket::bind(loopback()).await.unwrap();
    let state_addr = SocketAddr::from(([127, 0, 0, 1], driver.state_port()));
    socket.send_to(b"garbage;;", state_addr).await.unwrap();
    let other = tokio::net::UdpSocket::bind(SocketAddr::from(([127, 0, 0, 2], 0))).await;
    tokio::time::sleep(Duration::from_millis(300)).await;
    // The simulator and this socket share 127.0.0.1: garbage from the
    // drone's IP is a parse error.
    assert_eq!(driver.counters().parse_errors, 1);
    if let Ok(other) = other {
        other.send_to(b"garbage", state_addr).await.unwrap();
        tokio::time::sleep(Duration::from_millis(300)).await;
        assert_eq!(driver.counters().foreign_datagrams, 1);
        assert_eq!(driver.counters().parse_errors, 1);
    }
    assert!(driver.link_alive());
}

struct SharedSink(Arc<Mutex<Vec<u8>>>);

impl Write for SharedSink {
    fn write(&mut self, bytes: &[u8]) -> std::io::Result<usize> {
        self.0.lock().unwrap().extend_from_slice(bytes);
        Ok(bytes.len())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

#[tokio::test(start_paused = true)]
async fn the_video_stream_arrives_whole() {
    let sim_config = TelloSimConfig {
        video_loops: Some(2),
        ..TelloSimConfig::default()
    };
    let (mut driver, sim) = rig(driver_config(), sim_config, None).await;
    driver.connect().await.unwrap();
    let buffer = Arc::new(Mutex::new(Vec::new()));
    driver
        .video_on(Box::new(SharedSink(Arc::clone(&buffer))))
        .await
        .unwrap();
    tokio::time::sleep(Duration::from_secs(6)).await;
    let stats = driver.video_off().await.unwrap();
    let per_loop = VIDEO_CLIP.len().div_ceil(VIDEO_DATAGRAM_LEN) as u64;
    assert_eq!(sim.counters().video_datagrams_sent, 2 * per_loop);
    assert_eq!(stats.datagrams, 2 * per_loop);
    assert_eq!(stats.bytes, 2 * VIDEO_CLIP.len() as u64);
    assert_eq!(stats.frames, 2 * VIDEO_CLIP_FRAMES);
    assert_eq!(FrameCounter::count(VIDEO_CLIP), VIDEO_CLIP_FRAMES);
    let received = buffer.lock().unwrap().clone();
    assert_eq!(received, [VIDEO_CLIP, VIDEO_CLIP].concat());
    let executed: Vec<String> = sim.executed().into_iter().map(|e| e.command).collect();
    assert_eq!(executed, ["command", "streamon", "streamoff"]);
}

/// How long a call may take: its timeouts and a margin.
async fn bounded<T>(limit: Duration, seed: u64, what: &str, f: impl Future<Output = T>) -> T {
    let start = Instant::now();
    match tokio::time::timeout(limit + Duration::from_secs(1), f).await {
        Ok(value) => value,
        Err(_) => panic!(
            "seed {seed}: `{what}` hung beyond {limit:?} (after {:?})",
            start.elapsed()
        ),
    }
}

#[tokio::test(start_paused = true)]
async fn lossy_links_never_fly_a_motion_twice() {
    let config = driver_config();
    let c = config.clone();
    let attempts = 1 + c.read_retries;
    let idempotent = c.command_timeout * attempts;
    let (mut flights, mut emergencies) = (0, 0);
    for seed in 0..40u64 {
        let sim_config = TelloSimConfig {
            faults: FaultConfig {
                loss_pct: 20.0,
                dup_pct: 5.0,
                reorder_pct: 5.0,
                delay_s: 0.005,
                jitter_s: 0.02,
                seed,
                ..FaultConfig::default()
            },
            ..TelloSimConfig::default()
        };
        let (mut driver, sim) = rig(config.clone(), sim_config, None).await;
        let connect_limit = idempotent + c.command_timeout;
        if let Err(e) = bounded(connect_limit, seed, "connect", driver.connect()).await {
            assert_eq!(e.kind(), ErrorKind::Timeout, "seed {seed}: {e}");
            continue;
        }
        if let Err(e) = bounded(idempotent, seed, "battery?", driver.battery_pct()).await {
            assert_eq!(e.kind(), ErrorKind::Timeout, "seed {seed}: {e}");
        }
        let takeoff = bounded(c.takeoff_land_timeout, seed, "takeoff", driver.takeoff()).await;
        match &takeoff {
            Ok(()) => {
                let s = sim.state();
                assert!(s.flying && s.motors_on, "seed {seed}: takeoff Ok but {s:?}");
                flights += 1;
            }
            Err(e) => assert_eq!(e.kind(), ErrorKind::Timeout, "seed {seed}: {e}"),
        }
        if takeoff.is_ok() {
            let go = driver.move_by(Vector3::new(0.6, -0.2, 0.0), 0.5);
            if let Err(e) = bounded(c.command_timeout * 2, seed, "go", go).await {
                assert!(
                    matches!(e.kind(), ErrorKind::Timeout | ErrorKind::Rejected),
                    "seed {seed}: {e}"
                );
            }
            let turn = driver.rotate(1.0);
            if let Err(e) = bounded(c.command_timeout * 2, seed, "ccw", turn).await {
                assert!(
                    matches!(e.kind(), ErrorKind::Timeout | ErrorKind::Rejected),
                    "seed {seed}: {e}"
                );
            }
        }
        let land = if seed % 4 == 0 {
            Err(())
        } else {
            bounded(c.takeoff_land_timeout, seed, "land", driver.land())
                .await
                .map_err(|e| {
                    assert!(
                        matches!(e.kind(), ErrorKind::Timeout | ErrorKind::Rejected),
                        "seed {seed}: {e}"
                    );
                })
        };
        match land {
            Ok(()) => assert!(!sim.state().motors_on, "seed {seed}: landed but motors on"),
            Err(()) => {
                emergencies += 1;
                let stop = driver.emergency();
                bounded(c.emergency_timeout, seed, "emergency", stop)
                    .await
                    .unwrap_or_else(|e| panic!("seed {seed}: emergency: {e}"));
                assert!(
                    !sim.state().motors_on,
                    "seed {seed}: emergency left motors on"
                );
            }
        }
        assert_no_motion_twice(&sim, seed);
    }
    assert!(flights >= 24, "only {flights} of 40 took off");
    assert!(emergencies >= 10);
}

/// On the real clock: a short flight with short timeouts.
#[tokio::test]
async fn a_real_time_flight() {
    let config = TelloConfig {
        command_timeout: Duration::from_millis(500),
        takeoff_land_timeout: Duration::from_secs(4),
        ..driver_config()
    };
    let sim_config = TelloSimConfig {
        climb_speed_m_s: 2.0,
        descent_speed_m_s: 2.0,
        ..TelloSimConfig::default()
    };
    let (mut driver, sim) = rig(config, sim_config, None).await;
    let start = std::time::Instant::now();
    driver.connect().await.unwrap();
    assert_eq!(driver.battery_pct().await.unwrap(), 87);
    driver.takeoff().await.unwrap();
    assert!(sim.state().flying);
    driver.land().await.unwrap();
    assert!(!sim.state().motors_on);
    assert!(start.elapsed() < Duration::from_secs(5));
}

#[tokio::test(start_paused = true)]
async fn the_drone_lands_by_itself_unless_kept_alive() {
    let (mut driver, sim) = rig(driver_config(), TelloSimConfig::default(), None).await;
    driver.connect().await.unwrap();
    driver.takeoff().await.unwrap();
    for _ in 0..6 {
        tokio::time::sleep(Duration::from_secs(5)).await;
        driver.keep_alive().await.unwrap();
    }
    assert!(sim.state().flying);
    tokio::time::sleep(Duration::from_secs(20)).await;
    assert!(!sim.state().flying && !sim.state().motors_on);
    assert!(!driver.telemetry().borrow().unwrap().motors_running);
}

#[tokio::test(start_paused = true)]
async fn dropping_the_driver_stops_its_receivers() {
    let (mut driver, _sim) = rig(driver_config(), TelloSimConfig::default(), None).await;
    driver.connect().await.unwrap();
    let state_addr = SocketAddr::from(([127, 0, 0, 1], driver.state_port()));
    let telemetry = driver.telemetry();
    drop(driver);
    tokio::time::sleep(Duration::from_millis(50)).await;
    // The state socket is closed: its port can be bound again, and the
    // telemetry channel is closed.
    tokio::net::UdpSocket::bind(state_addr).await.unwrap();
    assert!(telemetry.has_changed().is_err());
}

/// The driver, connected to a [`scripted_drone`].
async fn connected_to_scripted_drone(answer_motions: bool, fake_ok: bool) -> TelloDriver {
    let mut driver = TelloDriver::bind(driver_config()).await.unwrap();
    let drone = scripted_drone(driver.state_port(), answer_motions, fake_ok).await;
    driver.set_drone_addr(drone);
    driver.connect().await.unwrap();
    driver
}

/// A scripted drone: answers `command`; `takeoff` starts the motors (its
/// `time` ticks, `h` goes to 80 cm) and `land` stops them, each answered
/// only if `answer_motions`; with `fake_ok` every command is answered
/// `ok` (twice) but nothing ever moves.
async fn scripted_drone(state_port: u16, answer_motions: bool, fake_ok: bool) -> SocketAddr {
    let socket = tokio::net::UdpSocket::bind(loopback()).await.unwrap();
    let addr = socket.local_addr().unwrap();
    tokio::spawn(async move {
        let state_to = SocketAddr::from(([127, 0, 0, 1], state_port));
        let mut motors = false;
        let mut time_s = 0.0_f64;
        let mut tick = tokio::time::interval(Duration::from_millis(100));
        let mut buf = [0u8; 256];
        loop {
            tokio::select! {
                received = socket.recv_from(&mut buf) => {
                    let (len, from) = received.unwrap();
                    let command = String::from_utf8_lossy(&buf[..len]).to_string();
                    if fake_ok {
                        socket.send_to(b"ok", from).await.unwrap();
                        socket.send_to(b"ok", from).await.unwrap();
                        continue;
                    }
                    match command.as_str() {
                        "command" => { socket.send_to(b"ok", from).await.unwrap(); }
                        "takeoff" | "land" => {
                            motors = command == "takeoff";
                            if answer_motions {
                                socket.send_to(b"ok", from).await.unwrap();
                            }
                        }
                        _ => {} // A lost answer.
                    }
                }
                _ = tick.tick() => {
                    if motors {
                        time_s += 0.1;
                    }
                    let state = TelloState {
                        pad: None,
                        pitch_deg: 0, roll_deg: 0, yaw_deg: 0,
                        vgx_dm_s: 0, vgy_dm_s: 0, vgz_dm_s: 0,
                        templ_c: 60, temph_c: 62,
                        tof_cm: if motors { 80 } else { 10 },
                        h_cm: if motors { 80 } else { 0 },
                        bat_pct: 80, baro_m: 100.0,
                        time_s: time_s as i32,
                        agx_mg: 0.0, agy_mg: 0.0, agz_mg: -1000.0,
                    };
                    let _ = socket.send_to(state.to_string().as_bytes(), state_to).await;
                }
            }
        }
    });
    addr
}

#[tokio::test(start_paused = true)]
async fn a_stale_or_fake_ok_does_not_fake_a_takeoff() {
    let mut driver = connected_to_scripted_drone(false, true).await;
    let start = Instant::now();
    let takeoff = driver.takeoff().await;
    assert_eq!(takeoff.unwrap_err().kind(), ErrorKind::Timeout);
    assert!(start.elapsed() >= driver.config().takeoff_land_timeout);
    assert!(start.elapsed() < driver.config().takeoff_land_timeout + Duration::from_secs(1));
}

#[tokio::test(start_paused = true)]
async fn lost_answers_are_resolved_from_the_telemetry() {
    let mut driver = connected_to_scripted_drone(false, false).await;
    let start = Instant::now();
    driver.takeoff().await.unwrap();
    assert!(
        start.elapsed() < Duration::from_secs(2),
        "{:?}",
        start.elapsed()
    );
    // A `go` without an answer that nothing in the telemetry confirms:
    // not confirmed, never resent.
    let moved = driver.move_by(Vector3::new(1.0, 0.0, 0.0), 0.5).await;
    assert_eq!(moved.unwrap_err().kind(), ErrorKind::Timeout);
    let start = Instant::now();
    driver.land().await.unwrap();
    assert!(
        start.elapsed() < Duration::from_secs(4),
        "{:?}",
        start.elapsed()
    );
    assert!(!driver.telemetry().borrow().unwrap().motors_running);
}

#[tokio::test(start_paused = true)]
async fn hover_interrupts_a_move_so_that_land_is_obeyed() {
    let (mut driver, sim) = rig(driver_config(), TelloSimConfig::default(), None).await;
    driver.connect().await.unwrap();
    driver.takeoff().await.unwrap();
    // A long climb from another client keeps the drone busy.
    let socket = tokio::net::UdpSocket::bind(loopback()).await.unwrap();
    socket.send_to(b"up 300", sim.addr()).await.unwrap();
    tokio::time::sleep(Duration::from_millis(200)).await;
    assert!(sim.state().busy);
    driver.hover().await.unwrap();
    tokio::time::sleep(Duration::from_millis(100)).await;
    assert!(!sim.state().busy, "`stop` ends the move");
    let height_m = sim.state().height_m;
    tokio::time::sleep(Duration::from_secs(1)).await;
    assert!(
        (sim.state().height_m - height_m).abs() < 0.01,
        "and it hovers"
    );
    driver.land().await.unwrap();
    assert!(!sim.state().motors_on);
    let commands: Vec<String> = sim.executed().into_iter().map(|e| e.command).collect();
    assert!(
        commands.ends_with(&["up 300".to_owned(), "stop".to_owned(), "land".to_owned()]),
        "{commands:?}"
    );
}

#[tokio::test(start_paused = true)]
async fn an_instant_ok_does_not_fake_a_move() {
    // The fake drone answers everything `ok` at once and never moves: a
    // 1 m `go` at 0.5 m/s cannot be done in no time, so its `ok`s are stale
    // and the move times out (not confirmed) instead of "arriving".
    let mut driver = connected_to_scripted_drone(false, true).await;
    let start = Instant::now();
    let moved = driver.move_by(Vector3::new(1.0, 0.0, 0.0), 0.5).await;
    assert_eq!(moved.unwrap_err().kind(), ErrorKind::Timeout);
    assert!(
        start.elapsed() >= Duration::from_secs(2),
        "{:?}",
        start.elapsed()
    );
}

/// A state string as the drone sends it, with `time` set to `time_s`.
fn state_with_time(time_s: i32) -> String {
    TelloState {
        pad: None,
        pitch_deg: 0,
        roll_deg: 0,
        yaw_deg: 0,
        vgx_dm_s: 0,
        vgy_dm_s: 0,
        vgz_dm_s: 0,
        templ_c: 60,
        temph_c: 62,
        tof_cm: 10,
        h_cm: 0,
        bat_pct: 87,
        baro_m: 100.0,
        time_s,
        agx_mg: 0.0,
        agy_mg: 0.0,
        agz_mg: -1000.0,
    }
    .to_string()
}

#[tokio::test(start_paused = true)]
async fn extreme_state_times_from_the_drone_do_not_kill_the_receiver() {
    let (mut driver, sim) = rig(driver_config(), TelloSimConfig::default(), None).await;
    driver.connect().await.unwrap();
    // Same IP as the simulator: these count as the drone's.
    let socket = tokio::net::UdpSocket::bind(loopback()).await.unwrap();
    let state_addr = SocketAddr::from(([127, 0, 0, 1], driver.state_port()));
    for time_s in [i32::MIN, i32::MIN, i32::MIN + 1, -1] {
        let line = state_with_time(time_s);
        socket.send_to(line.as_bytes(), state_addr).await.unwrap();
        tokio::time::sleep(Duration::from_millis(30)).await;
    }
    let before = driver.counters();
    assert_eq!(before.parse_errors, 4);
    tokio::time::sleep(Duration::from_secs(1)).await;
    let after = driver.counters();
    assert!(
        after.state_datagrams >= before.state_datagrams + 8,
        "{before:?} → {after:?}"
    );
    assert!(driver.link_alive());
    // Nothing faked a tick of the motor clock.
    assert!(!driver.telemetry().borrow().unwrap().motors_running);
    assert!(!sim.state().motors_on);
    driver.takeoff().await.unwrap();
    driver.land().await.unwrap();
}

/// With the state receiver gone, `emergency` keeps resending and gives up
/// at its deadline. Run on a thread of its own, watched on the real
/// clock, so that a wait that spins without yielding fails the test
/// instead of hanging it.
#[test]
fn an_emergency_without_a_state_receiver_ends_at_its_deadline() {
    let (done_tx, done_rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let runtime = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .start_paused(true)
            .build()
            .unwrap();
        let outcome = runtime.block_on(async {
            let (mut driver, sim) = flying(FaultConfig {
                emergency_reply_prob: 0.0,
                ..FaultConfig::default()
            })
            .await;
            driver.end_state_task();
            let start = Instant::now();
            let result = driver.emergency().await;
            let elapsed = start.elapsed();
            let sent = sim
                .executed()
                .iter()
                .filter(|e| e.command == "emergency")
                .count();
            (
                result.map_err(|e| e.kind()),
                elapsed,
                driver.config().emergency_timeout,
                sent,
                sim.state().motors_on,
            )
        });
        let _ = done_tx.send(outcome);
    });
    let (result, elapsed, timeout, sent, motors_on) = done_rx
        .recv_timeout(Duration::from_secs(30))
        .expect("`emergency` without a state receiver did not end");
    assert_eq!(result, Err(ErrorKind::Disconnected));
    assert!(elapsed >= timeout && elapsed < timeout + Duration::from_millis(500));
    // The first resend stopped the drone; the others went out all the same.
    assert!(sent >= 2, "{sent}");
    assert!(!motors_on);
}

/// A relay for the state stream: what arrives on the returned port goes on
/// to `to_port` on loopback while the flag is true, and is dropped after.
async fn state_relay(to_port: u16) -> (u16, watch::Sender<bool>) {
    let socket = tokio::net::UdpSocket::bind(loopback()).await.unwrap();
    let port = socket.local_addr().unwrap().port();
    let to = SocketAddr::from(([127, 0, 0, 1], to_port));
    let (pass_tx, pass_rx) = watch::channel(true);
    tokio::spawn(async move {
        let mut buf = vec![0u8; 2048];
        while let Ok((len, _)) = socket.recv_from(&mut buf).await {
            if *pass_rx.borrow() {
                let _ = socket.send_to(&buf[..len], to).await;
            }
        }
    });
    (port, pass_tx)
}

#[tokio::test(start_paused = true)]
async fn land_and_stop_go_out_with_the_state_stream_cut() {
    let mut driver = TelloDriver::bind(driver_config()).await.unwrap();
    let (relay_port, pass) = state_relay(driver.state_port()).await;
    let sim = TelloSim::spawn(
        TelloSimConfig {
            bind: loopback(),
            state_port: relay_port,
            video_port: driver.video_port(),
            ..TelloSimConfig::default()
        },
        None,
    )
    .await
    .unwrap();
    driver.set_drone_addr(sim.addr());
    driver.connect().await.unwrap();
    driver.takeoff().await.unwrap();
    // The state stream stops; commands still get through.
    pass.send_replace(false);
    tokio::time::sleep(driver.config().telemetry_timeout * 2).await;
    assert!(!driver.link_alive());
    let hover = driver.hover().await;
    assert_eq!(hover.unwrap_err().kind(), ErrorKind::Disconnected);
    let land = driver.land().await;
    assert_eq!(land.unwrap_err().kind(), ErrorKind::Disconnected);
    tokio::time::sleep(Duration::from_millis(100)).await;
    let commands: Vec<String> = sim.executed().into_iter().map(|e| e.command).collect();
    assert!(
        commands.ends_with(&["takeoff".to_owned(), "stop".to_owned(), "land".to_owned()]),
        "{commands:?}"
    );
    tokio::time::sleep(Duration::from_secs(3)).await;
    assert!(!sim.state().motors_on && !sim.state().flying);
}

/// A datagram through [`command_proxy`].
#[derive(Debug, Clone, Copy)]
enum Leg<'a> {
    /// From the driver to the drone.
    Command(&'a str),
    /// From the drone to the driver, after the last command `to`.
    Reply { to: &'a str, text: &'a str },
}

/// A relay between the driver and the simulator's command port that drops
/// what `lose` picks; returns the address the driver should take for the
/// drone's. The simulator streams its state to the relay's IP, which is
/// the driver's too.
async fn command_proxy(
    sim: SocketAddr,
    driver: SocketAddr,
    lose: impl Fn(Leg<'_>) -> bool + Send + 'static,
) -> SocketAddr {
    let socket = tokio::net::UdpSocket::bind(loopback()).await.unwrap();
    let addr = socket.local_addr().unwrap();
    tokio::spawn(async move {
        let mut buf = vec![0u8; 2048];
        let mut last = String::new();
        while let Ok((len, from)) = socket.recv_from(&mut buf).await {
            let text = String::from_utf8_lossy(&buf[..len]).trim().to_owned();
            let (leg, to) = if from == sim {
                (
                    Leg::Reply {
                        to: &last,
                        text: &text,
                    },
                    driver,
                )
            } else {
                (Leg::Command(&text), sim)
            };
            if !lose(leg) {
                let _ = socket.send_to(&buf[..len], to).await;
            }
            if from != sim {
                last = text;
            }
        }
    });
    addr
}

/// The driver and the simulator as [`rig`] makes them, the simulator
/// with `faults`, connected and taken off.
async fn flying(faults: FaultConfig) -> (TelloDriver, TelloSimHandle) {
    let sim_config = TelloSimConfig {
        faults,
        ..TelloSimConfig::default()
    };
    let (mut driver, sim) = rig(driver_config(), sim_config, None).await;
    driver.connect().await.unwrap();
    driver.takeoff().await.unwrap();
    (driver, sim)
}

/// The rig, with the command link through [`command_proxy`] (losing
/// what `lose` picks), connected and taken off.
async fn flying_via_proxy(
    lose: impl Fn(Leg<'_>) -> bool + Send + 'static,
) -> (TelloDriver, TelloSimHandle) {
    // A full turn's timeout is longer than the drone's 15 s auto-land.
    let sim_config = TelloSimConfig {
        auto_land_s: 60.0,
        ..TelloSimConfig::default()
    };
    let (mut driver, sim) = rig(driver_config(), sim_config, None).await;
    let proxy = command_proxy(sim.addr(), driver.command_addr(), lose).await;
    driver.set_drone_addr(proxy);
    driver.connect().await.unwrap();
    driver.takeoff().await.unwrap();
    (driver, sim)
}

/// A reply `ok` to a move or a turn.
fn ok_to_a_move_or_turn(leg: Leg<'_>) -> bool {
    matches!(leg, Leg::Reply { to, text: "ok" } if is_move_or_turn(to))
}

fn is_move_or_turn(command: &str) -> bool {
    ["go ", "cw ", "ccw "]
        .iter()
        .any(|p| command.starts_with(p))
}

fn count(sim: &TelloSimHandle, command: &str) -> usize {
    sim.executed()
        .iter()
        .filter(|e| e.command == command)
        .count()
}

#[tokio::test(start_paused = true)]
async fn a_motion_whose_ok_is_lost_is_confirmed_from_the_telemetry() {
    let (mut driver, sim) = flying_via_proxy(ok_to_a_move_or_turn).await;
    let timeout = driver.config().command_timeout;
    let start = Instant::now();
    driver
        .move_by(Vector3::new(0.6, -0.3, 0.4), 0.5)
        .await
        .unwrap();
    // Resolved at the timeout, from the telemetry.
    assert!(start.elapsed() >= timeout, "{:?}", start.elapsed());
    let start = Instant::now();
    driver.rotate(1.0).await.unwrap();
    assert!(start.elapsed() >= timeout, "{:?}", start.elapsed());
    driver.rotate(-std::f64::consts::PI * 2.0).await.unwrap();
    driver
        .move_by(Vector3::new(0.0, 0.0, -0.3), 0.3)
        .await
        .unwrap();
    // Each executed once.
    for command in ["go 60 -30 40 50", "ccw 57", "cw 360", "go 0 0 -30 30"] {
        assert_eq!(count(&sim, command), 1, "{command}: {:?}", sim.executed());
    }
    assert!(
        (sim.state().height_m - 0.9).abs() < 0.02,
        "{:?}",
        sim.state()
    );
    driver.land().await.unwrap();
    assert_no_motion_twice(&sim, 0);
}

#[tokio::test(start_paused = true)]
async fn a_motion_that_did_not_happen_is_not_confirmed() {
    // The drone never hears the motion.
    let (mut driver, sim) =
        flying_via_proxy(|leg| matches!(leg, Leg::Command(c) if is_move_or_turn(c))).await;
    let not_confirmed = |e: crate::Error| {
        assert_eq!(e.kind(), ErrorKind::Timeout, "{e}");
        assert!(e.message().contains("not confirmed"), "{e}");
    };
    not_confirmed(
        driver
            .move_by(Vector3::new(1.0, 0.0, 0.0), 0.5)
            .await
            .unwrap_err(),
    );
    not_confirmed(
        driver
            .move_by(Vector3::new(0.0, 0.0, 0.2), 0.5)
            .await
            .unwrap_err(),
    );
    not_confirmed(driver.rotate(-0.5).await.unwrap_err());
    not_confirmed(driver.rotate(std::f64::consts::PI * 2.0).await.unwrap_err());
    let executed: Vec<String> = sim.executed().into_iter().map(|e| e.command).collect();
    assert_eq!(executed, ["command", "takeoff"]);
    driver.land().await.unwrap();
}

#[tokio::test(start_paused = true)]
async fn a_motion_cut_short_is_not_confirmed() {
    // The move's `ok` is lost, and it is stopped halfway by another client.
    let (mut driver, sim) = flying_via_proxy(ok_to_a_move_or_turn).await;
    let other = tokio::net::UdpSocket::bind(loopback()).await.unwrap();
    let sim_addr = sim.addr();
    let stopper = tokio::spawn(async move {
        tokio::time::sleep(Duration::from_secs(1)).await;
        other.send_to(b"stop", sim_addr).await.unwrap();
    });
    let moved = driver.move_by(Vector3::new(1.0, 0.0, 0.0), 0.5).await;
    stopper.await.unwrap();
    let e = moved.unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Timeout, "{e}");
    assert!(e.message().contains("not confirmed"), "{e}");
    assert_eq!(count(&sim, "go 100 0 0 50"), 1);
    driver.land().await.unwrap();
}

#[tokio::test(start_paused = true)]
async fn a_dropped_motion_leaves_the_drone_commanded_to_stop() {
    let (mut driver, sim) = rig(driver_config(), TelloSimConfig::default(), None).await;
    driver.connect().await.unwrap();
    // Dropped in the climb.
    let takeoff = tokio::time::timeout(Duration::from_secs(1), driver.takeoff()).await;
    assert!(takeoff.is_err(), "still climbing after 1 s");
    tokio::time::sleep(Duration::from_millis(100)).await;
    let s = sim.state();
    assert!(s.flying && !s.busy && s.height_m < 0.8, "{s:?}");
    // Dropped mid-move.
    let go = driver.move_by(Vector3::new(0.0, 0.0, 1.0), 0.5);
    assert!(
        tokio::time::timeout(Duration::from_secs(1), go)
            .await
            .is_err()
    );
    tokio::time::sleep(Duration::from_millis(100)).await;
    let height_m = sim.state().height_m;
    assert!(!sim.state().busy);
    tokio::time::sleep(Duration::from_secs(1)).await;
    assert!((sim.state().height_m - height_m).abs() < 0.01, "it hovers");
    // Dropped mid-turn.
    let turn = tokio::time::timeout(Duration::from_millis(500), driver.rotate(2.0)).await;
    assert!(turn.is_err());
    tokio::time::sleep(Duration::from_millis(100)).await;
    assert!(!sim.state().busy);
    let commands: Vec<String> = sim.executed().into_iter().map(|e| e.command).collect();
    assert_eq!(
        commands,
        [
            "command",
            "takeoff",
            "stop",
            "go 0 0 100 50",
            "stop",
            "ccw 115",
            "stop"
        ]
    );
    // A dropped land is exempt: the landing goes on.
    let land = tokio::time::timeout(Duration::from_millis(300), driver.land()).await;
    assert!(land.is_err());
    tokio::time::sleep(Duration::from_secs(5)).await;
    assert!(!sim.state().motors_on);
    assert_eq!(count(&sim, "stop"), 3);
}

/// A drone that answers `command` with `ok` and anything else with
/// garbage, and sends the state port garbage (or, with `valid_state`, a
/// good state) every 100 ms.
async fn garbage_drone(state_port: u16, valid_state: bool) -> SocketAddr {
    let socket = tokio::net::UdpSocket::bind(loopback()).await.unwrap();
    let addr = socket.local_addr().unwrap();
    tokio::spawn(async move {
        let state_to = SocketAddr::from(([127, 0, 0, 1], state_port));
        let mut tick = tokio::time::interval(Duration::from_millis(100));
        let mut buf = [0u8; 256];
        loop {
            tokio::select! {
                received = socket.recv_from(&mut buf) => {
                    let (len, from) = received.unwrap();
                    let reply: &[u8] = if &buf[..len] == b"command" { b"ok" } else { b"banana\x1b[2J" };
                    socket.send_to(reply, from).await.unwrap();
                }
                _ = tick.tick() => {
                    let state = TelloState {
                        pad: None,
                        pitch_deg: 0, roll_deg: 0, yaw_deg: 0,
                        vgx_dm_s: 0, vgy_dm_s: 0, vgz_dm_s: 0,
                        templ_c: 60, temph_c: 62,
                        tof_cm: 10, h_cm: 0,
                        bat_pct: 80, baro_m: 100.0,
                        time_s: 0,
                        agx_mg: 0.0, agy_mg: 0.0, agz_mg: -1000.0,
                    }
                    .to_string();
                    let datagram = if valid_state { state.as_bytes() } else { b"pitch:x;roll:;;garbage".as_slice() };
                    let _ = socket.send_to(datagram, state_to).await;
                }
            }
        }
    });
    addr
}

/// State datagrams that arrive but do not parse are not "no state"; nor
/// are answers that come but are garbage "no answer".
#[tokio::test(start_paused = true)]
async fn garbage_is_named_as_garbage_not_as_silence() {
    let mut driver = TelloDriver::bind(driver_config()).await.unwrap();
    let drone = garbage_drone(driver.state_port(), false).await;
    driver.set_drone_addr(drone);
    let e = driver.connect().await.unwrap_err();
    let shown = e.to_string();
    assert_eq!(e.kind(), ErrorKind::Disconnected, "{shown}");
    assert!(!shown.contains("no state arrived"), "{shown}");
    assert!(
        shown.contains("state datagrams arrived but none was a valid state"),
        "{shown}"
    );

    let mut driver = connected_to_scripted_drone(true, false).await;
    // The scripted drone loses `battery?`: silence is "no answer".
    let e = driver.battery_pct().await.unwrap_err();
    assert!(e.to_string().contains("no answer in"), "{e}");

    let mut driver = TelloDriver::bind(driver_config()).await.unwrap();
    let drone = garbage_drone(driver.state_port(), true).await;
    driver.set_drone_addr(drone);
    driver.connect().await.unwrap();
    let e = driver.battery_pct().await.unwrap_err();
    let shown = e.to_string();
    assert!(!shown.contains("no answer"), "{shown}");
    assert!(shown.contains("answers came but none was one"), "{shown}");
    assert!(shown.contains("banana\\u{1b}[2J"), "{shown}");
}
