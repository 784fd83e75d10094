//! Both drivers against the simulator on real time: the URCap socket and
//! RTU over TCP on loopback, and Modbus RTU on a pseudo-terminal pair that
//! `socat` makes.

use std::path::PathBuf;
use std::process::{Child, Command as Process, Stdio};
use std::time::Duration;

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;

use super::*;
use crate::ErrorKind;
use crate::device::{GraspOutcome, GripStatus, Gripper, watch_grip};
use crate::sim::{SimCarrier, SimWorld};

const ACTIVATION: Duration = Duration::from_millis(200);

#[derive(Debug, Clone, Copy, PartialEq)]
enum Via {
    Urcap,
    RtuTcp,
}

struct Rig {
    gripper: RobotiqGripper,
    sim: RobotiqSimHandle,
    world: SimWorld,
}

fn loopback() -> std::net::SocketAddr {
    std::net::SocketAddr::from(([127, 0, 0, 1], 0))
}

fn quick(transport: Transport) -> RobotiqConfig {
    RobotiqConfig {
        reply_timeout: Duration::from_millis(150),
        stall_timeout: Duration::from_millis(400),
        poll_interval: Duration::from_millis(5),
        activation_timeout: Duration::from_secs(3),
        ..RobotiqConfig::new(transport)
    }
}

/// A 2F-140 model (its noise seeded with `seed`) over a fresh simulated
/// carrier, the MAV between the fingers if `mav_in_hand`, and its world.
fn model(mav_in_hand: bool, seed: u64) -> (RobotiqModel, SimWorld) {
    let carrier = SimCarrier::new(crate::sim::tests::config()).expect("carrier");
    let world = carrier.world();
    if mav_in_hand {
        let at = world.world_from_gripper() * world.config().gripper_from_mav;
        assert!(world.set_world_from_mav(at));
    }
    let model =
        RobotiqModel::new(carrier.gripper, Scale::F2_140, seed).with_activation_time(ACTIVATION);
    (model, world)
}

/// A simulator over a fresh simulated carrier, the MAV between the
/// fingers if `mav_in_hand`, and a driver connected to it.
async fn rig(via: Via, mav_in_hand: bool) -> Rig {
    let (model, world) = model(mav_in_hand, 1);
    let config = match via {
        Via::Urcap => RobotiqSimConfig {
            socket: Some(loopback()),
            ..RobotiqSimConfig::default()
        },
        Via::RtuTcp => RobotiqSimConfig {
            rtu_tcp: Some(loopback()),
            ..RobotiqSimConfig::default()
        },
    };
    let sim = RobotiqSim::bind(model, &config)
        .await
        .expect("bind")
        .spawn();
    let transport = match via {
        Via::Urcap => Transport::Urcap(sim.socket.expect("socket")),
        Via::RtuTcp => Transport::RtuTcp(sim.rtu_tcp.expect("rtu")),
    };
    let gripper = RobotiqGripper::connect(quick(transport))
        .await
        .expect("connect");
    Rig {
        gripper,
        sim,
        world,
    }
}

const VIAS: [Via; 2] = [Via::Urcap, Via::RtuTcp];

/// The grip's status once watching it (every 10 ms) ends, as it must
/// within 2 s of a slip.
async fn until_the_slip(gripper: &mut RobotiqGripper) -> GripStatus {
    tokio::time::timeout(
        Duration::from_secs(2),
        watch_grip(gripper, Duration::from_millis(10)),
    )
    .await
    .expect("the watch ends on the slip")
    .expect("status")
}

#[tokio::test]
async fn a_grasp_of_the_mav_holds_it_and_an_open_lets_it_go() {
    for via in VIAS {
        let mut r = rig(via, true).await;
        r.gripper.activate().await.expect("activate");
        assert!(r.world.gripper_active());
        assert!((r.gripper.position_m().await.expect("pos") - 0.14).abs() < 1e-3);
        let outcome = r.gripper.close(40.0, 0.25).await.expect("close");
        let width = r.world.config().mav_size_m[1];
        match outcome {
            GraspOutcome::Grasped { width_m } => {
                assert!(
                    (width_m - width).abs() < 0.14 / 255.0 + 1e-9,
                    "{via:?}: {width_m}"
                )
            }
            GraspOutcome::Missed => panic!("{via:?}: missed the MAV between the fingers"),
        }
        assert!(r.world.mav_held(), "{via:?}");
        assert!(r.gripper.grip_status().await.expect("grip").holding());
        r.gripper.open().await.expect("open");
        assert!(!r.world.mav_held(), "{via:?}");
        assert!((r.world.gripper_opening_m() - 0.14).abs() < 1e-9);
        // Idempotent: an active gripper is not re-homed.
        r.gripper.activate().await.expect("activate again");
        assert!(r.gripper.fault().await.expect("fault").is_none());
    }
}

#[tokio::test]
async fn a_close_on_nothing_is_a_miss_never_a_grip() {
    for via in VIAS {
        let mut r = rig(via, false).await;
        r.gripper.activate().await.expect("activate");
        let t0 = tokio::time::Instant::now();
        assert_eq!(
            r.gripper.close(40.0, 0.25).await.expect("close"),
            GraspOutcome::Missed
        );
        // The stroke took its time at 250 mm/s.
        assert!(
            t0.elapsed() >= Duration::from_millis(500),
            "{via:?}: {:?}",
            t0.elapsed()
        );
        assert!(!r.world.mav_held());
        assert!(matches!(
            r.gripper.grip_status().await.expect("grip"),
            GripStatus::Empty { width_m } if width_m < 1e-9
        ));
        // The MAV in the hand, but the close misses it (injected).
        let mut r = rig(via, true).await;
        r.gripper.activate().await.expect("activate");
        r.sim.model.miss_next_grasp();
        assert_eq!(
            r.gripper.close(40.0, 0.25).await.expect("close"),
            GraspOutcome::Missed
        );
        assert!(!r.world.mav_held());
    }
}

#[tokio::test]
async fn a_slip_while_the_arm_moves_ends_the_grip_watch() {
    for via in VIAS {
        let mut r = rig(via, true).await;
        r.gripper.activate().await.expect("activate");
        assert!(matches!(
            r.gripper.close(40.0, 0.1).await,
            Ok(GraspOutcome::Grasped { .. })
        ));
        let model = r.sim.model.clone();
        let slip = tokio::spawn(async move {
            tokio::time::sleep(Duration::from_millis(150)).await;
            assert!(model.slip());
        });
        let t0 = tokio::time::Instant::now();
        let status = until_the_slip(&mut r.gripper).await;
        slip.await.expect("slip");
        assert!(!status.holding(), "{via:?}: {status:?}");
        assert!(
            t0.elapsed() < Duration::from_millis(400),
            "{via:?}: {:?}",
            t0.elapsed()
        );
        assert!(!r.world.mav_held());
        // The fingers go on to their position: nothing in them.
        tokio::time::sleep(Duration::from_millis(1200)).await;
        assert!(matches!(
            r.gripper.grip_status().await.expect("grip"),
            GripStatus::Empty { .. }
        ));
    }
}

#[tokio::test]
async fn every_fault_code_is_reported_with_its_meaning_and_activation_clears_it() {
    for via in VIAS {
        let mut r = rig(via, false).await;
        r.gripper.activate().await.expect("activate");
        for code in [5u8, 7, 8, 9, 10, 11, 12, 13, 14, 15] {
            r.sim.model.inject_fault(code);
            let fault = r.gripper.fault().await.expect("fault").expect("a fault");
            assert_eq!(fault.code, code);
            assert_eq!(fault.description, registers::describe_fault(code));
            if (10..=15).contains(&code) {
                assert!(fault.description.contains("rising edge on rACT"), "{code}");
            }
            if matches!(code, 5 | 7) {
                assert!(fault.description.contains("activation is needed"), "{code}");
            }
            if code != 9 {
                let e = r
                    .gripper
                    .close(40.0, 0.25)
                    .await
                    .expect_err("a faulted close");
                assert_eq!(e.kind(), ErrorKind::Fault, "{via:?} {code}: {e}");
                assert!(e.to_string().contains(&format!("gFLT {code}")), "{e}");
            }
            // Activation from the faulted state: the reset and the rising edge.
            r.gripper.activate().await.expect("activate from the fault");
            assert!(
                r.gripper.fault().await.expect("fault").is_none(),
                "{via:?} {code}"
            );
            r.gripper.open().await.expect("open after the fault");
        }
    }
}

#[tokio::test]
async fn a_command_before_activation_is_refused_and_never_activates() {
    for via in VIAS {
        let mut r = rig(via, false).await;
        let e = r
            .gripper
            .close(40.0, 0.25)
            .await
            .expect_err("not activated");
        assert_eq!(e.kind(), ErrorKind::Rejected, "{via:?}: {e}");
        assert!(
            !r.sim.model.command().act,
            "a close must not activate the gripper"
        );
        assert!(e.to_string().contains("not activated"), "{e}");
        r.gripper.activate().await.expect("activate");
        assert_eq!(
            r.gripper.close(40.0, 0.25).await.expect("close"),
            GraspOutcome::Missed
        );
        // Out-of-range arguments are refused before anything is sent.
        for (f, v) in [(5.0, 0.1), (40.0, 0.5), (f64::NAN, 0.1)] {
            let e = r.gripper.close(f, v).await.expect_err("out of range");
            assert_eq!(e.kind(), ErrorKind::Rejected);
        }
    }
}

#[tokio::test]
async fn a_disconnect_mid_close_is_disconnected_and_a_later_command_reconnects() {
    for via in VIAS {
        let mut r = rig(via, false).await;
        r.gripper.activate().await.expect("activate");
        let model = r.sim.model.clone();
        let cut = tokio::spawn(async move {
            tokio::time::sleep(Duration::from_millis(200)).await;
            model.disconnect();
        });
        // 140 mm at 30 mm/s: 4.7 s, cut after 0.2 s.
        let e = r
            .gripper
            .close(40.0, 0.03)
            .await
            .expect_err("cut mid-close");
        cut.await.expect("cut");
        assert_eq!(e.kind(), ErrorKind::Disconnected, "{via:?}: {e}");
        r.sim.model.reconnect();
        let opening = r.gripper.position_m().await.expect("reconnected");
        assert!(opening < 0.14 && opening > 0.0, "{via:?}: {opening}");
    }
}

#[tokio::test]
async fn a_dropped_close_leaves_a_whole_command_and_the_link_in_step() {
    for via in VIAS {
        let mut r = rig(via, false).await;
        r.gripper.activate().await.expect("activate");
        for cut_ms in [0u64, 1, 3, 20] {
            let close = r.gripper.close(40.0, 0.25);
            let _ = tokio::time::timeout(Duration::from_millis(cut_ms), close).await;
            // The command went out whole, or not at all; the next request
            // gets its own reply.
            let c = r.sim.model.command();
            assert!(c.position == 255 || c.position == 0, "{c:?}");
            r.gripper.open().await.expect("open after a dropped close");
            assert_eq!(r.sim.model.command().position, 0);
            assert!((r.gripper.position_m().await.expect("pos") - 0.14).abs() < 1e-3);
        }
    }
}

#[tokio::test]
async fn a_silent_gripper_times_out_and_a_slow_one_is_waited_for() {
    for via in VIAS {
        let mut r = rig(via, false).await;
        r.gripper.activate().await.expect("activate");
        r.sim.model.set_wire_faults(WireFaults {
            slow_reply_pct: 100.0,
            slow_reply: Duration::from_millis(60),
            ..WireFaults::default()
        });
        r.gripper
            .position_m()
            .await
            .expect("slow but within the timeout");
        r.sim.model.set_wire_faults(WireFaults {
            silent: true,
            ..WireFaults::default()
        });
        let e = r.gripper.position_m().await.expect_err("silent");
        assert_eq!(e.kind(), ErrorKind::Timeout, "{via:?}: {e}");
        r.sim.model.set_wire_faults(WireFaults::default());
        r.gripper.position_m().await.expect("answers again");
        // A reply later than the timeout: a timeout, then back in step.
        r.sim.model.set_wire_faults(WireFaults {
            slow_reply_pct: 100.0,
            slow_reply: Duration::from_millis(250),
            ..WireFaults::default()
        });
        let e = r.gripper.fault().await.expect_err("too slow");
        assert_eq!(e.kind(), ErrorKind::Timeout, "{via:?}: {e}");
        r.sim.model.set_wire_faults(WireFaults::default());
        tokio::time::sleep(Duration::from_millis(300)).await;
        assert!(r.gripper.fault().await.expect("in step").is_none());
    }
}

#[tokio::test]
async fn a_wrong_device_id_gets_no_reply() {
    let r = rig(Via::RtuTcp, false).await;
    let transport = Transport::RtuTcp(r.sim.rtu_tcp.expect("rtu"));
    let mut other = RobotiqGripper::connect(RobotiqConfig {
        device_id: 7,
        retries: 1,
        ..quick(transport)
    })
    .await
    .expect("connect");
    let e = other.position_m().await.expect_err("nobody is 7");
    assert_eq!(e.kind(), ErrorKind::Timeout);
    assert!(e.to_string().contains("device id 7"), "{e}");
}

/// Status reads and strokes under corrupted frames never report a state
/// that the gripper was not in.
async fn no_wrong_state_under_crc_errors(r: &mut Rig, crc_error_pct: f64) {
    r.gripper.activate().await.expect("activate");
    r.sim.model.set_wire_faults(WireFaults {
        crc_error_pct,
        ..WireFaults::default()
    });
    for _ in 0..3 {
        let outcome = r.gripper.close(40.0, 0.25).await.expect("close");
        assert!(
            matches!(outcome, GraspOutcome::Grasped { width_m } if (width_m - 0.0925).abs() < 1e-3),
            "{outcome:?}"
        );
        for _ in 0..60 {
            let s = r.gripper.status().await.expect("status");
            assert_eq!(s, r.sim.model.status(), "a status the gripper did not have");
        }
        r.gripper.open().await.expect("open");
        for _ in 0..60 {
            let s = r.gripper.status().await.expect("status");
            assert_eq!(s, r.sim.model.status(), "a status the gripper did not have");
        }
    }
    assert!(r.sim.model.corrupted_frames() > 0, "no frame was corrupted");
}

#[tokio::test]
async fn one_percent_crc_errors_over_tcp_never_report_a_wrong_state() {
    let mut r = rig(Via::RtuTcp, true).await;
    no_wrong_state_under_crc_errors(&mut r, 1.0).await;
}

/// A pseudo-terminal pair from socat: the simulator opens one end, the
/// driver the other. Killed when dropped.
struct PtyPair {
    child: Child,
    dir: PathBuf,
}

impl PtyPair {
    fn new(tag: &str) -> PtyPair {
        let dir = std::env::temp_dir().join(format!("mavlaunch-pty-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("dir");
        let end =
            |name: &str| format!("pty,raw,echo=0,ignoreeof,link={}", dir.join(name).display());
        let child = Process::new("socat")
            .args([end("sim"), end("driver")])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("socat (Debian's package socat) makes the pseudo-terminal pair");
        let pair = PtyPair { child, dir };
        for _ in 0..200 {
            if pair.end("sim").exists() && pair.end("driver").exists() {
                return pair;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        panic!("socat made no pseudo-terminals in {}", pair.dir.display());
    }

    fn end(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }
}

impl Drop for PtyPair {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

async fn serial_rig(pty: &PtyPair, mav_in_hand: bool) -> Rig {
    let (model, world) = model(mav_in_hand, 2);
    let config = RobotiqSimConfig {
        serial: Some(pty.end("sim")),
        ..RobotiqSimConfig::default()
    };
    let sim = RobotiqSim::bind(model, &config)
        .await
        .expect("open the sim's end")
        .spawn();
    let gripper = RobotiqGripper::connect(quick(Transport::RtuSerial {
        path: pty.end("driver"),
        baud_rate: 115_200,
    }))
    .await
    .expect("open the driver's end");
    Rig {
        gripper,
        sim,
        world,
    }
}

#[tokio::test]
async fn modbus_rtu_on_a_pseudo_terminal_grasps_misses_slips_and_survives_crc_errors() {
    let pty = PtyPair::new("serial");
    let mut r = serial_rig(&pty, true).await;
    r.gripper.activate().await.expect("activate");
    assert!(matches!(
        r.gripper.close(40.0, 0.25).await,
        Ok(GraspOutcome::Grasped { .. })
    ));
    assert!(r.world.mav_held());
    assert!(r.sim.model.slip());
    let status = until_the_slip(&mut r.gripper).await;
    assert!(!status.holding());
    r.gripper.open().await.expect("open");
    // The slipped MAV is taken away.
    assert!(r.world.redock());
    assert_eq!(
        r.gripper.close(40.0, 0.25).await.expect("close"),
        GraspOutcome::Missed
    );
    r.gripper.open().await.expect("open");
    r.sim.model.inject_fault(14);
    let fault = r.gripper.fault().await.expect("fault").expect("a fault");
    assert_eq!(fault.code, 14);
    r.gripper.activate().await.expect("activate from the fault");
    assert!(r.gripper.fault().await.expect("fault").is_none());
    drop(r);
    // The aborted simulator and the dropped link let go of their ends.
    tokio::time::sleep(Duration::from_millis(300)).await;
    let mut r = serial_rig(&pty, true).await;
    no_wrong_state_under_crc_errors(&mut r, 1.0).await;
}

#[tokio::test]
async fn bad_input_is_refused_without_a_panic() {
    let r = rig(Via::Urcap, false).await;
    let mut raw = TcpStream::connect(r.sim.socket.expect("socket"))
        .await
        .expect("connect");
    let mut ask = async |line: &[u8]| {
        raw.write_all(line).await.expect("send");
        let mut buf = [0u8; 64];
        let n = raw.read(&mut buf).await.expect("reply");
        String::from_utf8_lossy(&buf[..n]).into_owned()
    };
    for bad in [
        &b"GET XYZ\n"[..],
        b"SET POS 256\n",
        b"SET POS -1\n",
        b"SET OBJ 2\n",
        b"FLY\n",
        b"\xff\xfe\n",
        b"SET\n",
    ] {
        assert_eq!(ask(bad).await, "?\n", "{bad:?}");
    }
    assert_eq!(ask(&[b'x'; 200]).await, "?\n");
    assert_eq!(ask(b"\n").await, "?\n");
    assert_eq!(ask(b"GET STA\n").await, "STA 0\n");
    // Garbage frames on the Modbus side leave the simulator serving.
    let r = rig(Via::RtuTcp, false).await;
    let mut raw = TcpStream::connect(r.sim.rtu_tcp.expect("rtu"))
        .await
        .expect("connect");
    let garbage: Vec<u8> = (0..600u32)
        .map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8)
        .collect();
    raw.write_all(&garbage).await.expect("garbage");
    drop(raw);
    let mut again = RobotiqGripper::connect(quick(Transport::RtuTcp(r.sim.rtu_tcp.expect("rtu"))))
        .await
        .expect("connect");
    again.position_m().await.expect("still serving");
    // Registers outside the gripper's and other function codes: exceptions.
    let service = sim::modbus_server_for_tests(r.sim.model.clone());
    for (req, code) in [
        (
            tokio_modbus::Request::ReadInputRegisters(3000, 3),
            tokio_modbus::ExceptionCode::IllegalDataAddress,
        ),
        (
            tokio_modbus::Request::ReadInputRegisters(2006, 3),
            tokio_modbus::ExceptionCode::IllegalDataAddress,
        ),
        (
            tokio_modbus::Request::WriteMultipleRegisters(999, vec![0, 0].into()),
            tokio_modbus::ExceptionCode::IllegalDataAddress,
        ),
        (
            tokio_modbus::Request::WriteSingleCoil(0, true),
            tokio_modbus::ExceptionCode::IllegalFunction,
        ),
    ] {
        let answer = service(tokio_modbus::SlaveRequest {
            slave: 9,
            request: req,
        });
        assert_eq!(answer, Err(code));
    }
}
