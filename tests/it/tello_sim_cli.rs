//! `mavlaunch tello-sim` against a plain SDK 2.0 client: raw UDP, as any
//! stock Tello client speaks it (commands to 8889 answered to the sender,
//! the state string to the client's state port).

use std::net::UdpSocket;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

struct Sim(Child);

impl Drop for Sim {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn free_port() -> u16 {
    UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// Sends `command` until an answer comes (the simulator may still be
/// starting), and returns it.
fn ask(socket: &UdpSocket, to: &str, command: &str, patience: Duration) -> String {
    let deadline = Instant::now() + patience;
    let mut buf = [0u8; 1500];
    loop {
        socket.send_to(command.as_bytes(), to).unwrap();
        match socket.recv_from(&mut buf) {
            Ok((n, _)) => return String::from_utf8_lossy(&buf[..n]).trim().to_owned(),
            Err(_) if Instant::now() < deadline => continue,
            Err(e) => panic!("no answer to {command:?}: {e}"),
        }
    }
}

/// `tello-sim` on free loopback ports, with what `configure` adds (more
/// flags, its log): the simulator, its command address and the client's
/// state port.
fn spawn_sim(configure: impl FnOnce(&mut Command)) -> (Sim, String, u16) {
    let (command_port, state_port, video_port) = (free_port(), free_port(), free_port());
    let drone = format!("127.0.0.1:{command_port}");
    let mut command = Command::new(env!("CARGO_BIN_EXE_mavlaunch"));
    command
        .args(["tello-sim", "--bind", &drone])
        .args(["--state-port", &state_port.to_string()])
        .args(["--video-port", &video_port.to_string()])
        .stdout(Stdio::null())
        .stderr(Stdio::null());
    configure(&mut command);
    (Sim(command.spawn().unwrap()), drone, state_port)
}

/// A client whose `command` the simulator at `drone` answered `ok`.
fn connected_client(drone: &str) -> UdpSocket {
    let client = UdpSocket::bind("127.0.0.1:0").unwrap();
    client
        .set_read_timeout(Some(Duration::from_millis(300)))
        .unwrap();
    assert_eq!(
        ask(&client, drone, "command", Duration::from_secs(10)),
        "ok"
    );
    client
}

#[test]
fn a_stock_client_connects_reads_the_battery_and_state_takes_off_and_lands() {
    let (_sim, drone, state_port) = spawn_sim(|c| {
        c.args(["--battery-pct", "64"]);
    });
    let state = UdpSocket::bind(("127.0.0.1", state_port)).unwrap();
    state
        .set_read_timeout(Some(Duration::from_secs(2)))
        .unwrap();
    let client = connected_client(&drone);
    assert_eq!(
        ask(&client, &drone, "battery?", Duration::from_secs(2)),
        "64"
    );

    let mut buf = [0u8; 1500];
    let (n, _) = state.recv_from(&mut buf).unwrap();
    let line = String::from_utf8_lossy(&buf[..n]).to_string();
    for field in [
        "pitch:", "roll:", "yaw:", "vgx:", "tof:", "h:0;", "bat:64;", "baro:", "time:", "agz:",
    ] {
        assert!(line.contains(field), "state {line:?} lacks {field}");
    }

    // Takeoff and land answer `ok` once done: a few seconds each.
    client
        .set_read_timeout(Some(Duration::from_secs(20)))
        .unwrap();
    client.send_to(b"takeoff", &drone).unwrap();
    let (n, _) = client.recv_from(&mut buf).unwrap();
    assert_eq!(String::from_utf8_lossy(&buf[..n]).trim(), "ok");
    // Airborne: the state shows height.
    let deadline = Instant::now() + Duration::from_secs(3);
    let mut flying = false;
    while Instant::now() < deadline && !flying {
        let (n, _) = state.recv_from(&mut buf).unwrap();
        let line = String::from_utf8_lossy(&buf[..n]).to_string();
        flying = line.split(';').any(|f| {
            f.strip_prefix("h:")
                .and_then(|v| v.parse::<i32>().ok())
                .is_some_and(|h| h > 30)
        });
    }
    assert!(flying, "the state never showed the drone up");
    // Flying, an out-of-range move is refused (every axis under 20 cm).
    client.send_to(b"go 5 0 0 50", &drone).unwrap();
    let (n, _) = client.recv_from(&mut buf).unwrap();
    assert!(String::from_utf8_lossy(&buf[..n]).starts_with("error"));
    client.send_to(b"land", &drone).unwrap();
    let (n, _) = client.recv_from(&mut buf).unwrap();
    assert_eq!(String::from_utf8_lossy(&buf[..n]).trim(), "ok");
}

/// A newline inside a datagram is escaped in the simulator's log: it
/// cannot start a line of its own that reads like the simulator's.
#[test]
fn a_datagram_cannot_forge_a_log_line() {
    let log = tempfile::NamedTempFile::new().unwrap();
    let (sim, drone, _) = spawn_sim(|c| {
        c.env("MAVLAUNCH_LOG", "info").stderr(log.reopen().unwrap());
    });
    let client = connected_client(&drone);
    let forged = "battery?\nFORGED tello sim: emergency from the operator\x1b[2J";
    ask(&client, &drone, forged, Duration::from_secs(2));
    drop(sim);
    let text = std::fs::read_to_string(log.path()).unwrap();
    assert!(
        text.contains("battery?\\nFORGED tello sim: emergency from the operator\\u{1b}[2J"),
        "{text}"
    );
    assert!(
        text.lines().all(|l| !l.starts_with("FORGED")),
        "a forged line: {text}"
    );
    assert!(!text.contains("\x1b[2J"), "{text}");
}
