//! The live view's bounds (issue 24, section 2): `run --live` with 100
//! viewers at once, half of them never reading. At most
//! `live_max_clients` (4) are admitted, the others get HTTP 503; a slow
//! viewer is cut off or thinned, never buffered without bound, so the
//! process stays small while the mission completes (200 such viewers took
//! `run` from 57 MB to 1.07 GB before); slots come back as viewers go; and
//! another user on loopback needs the token.

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::Duration;

use futures::{SinkExt as _, StreamExt as _};
use serde_json::{Value, json};
use tokio_tungstenite::tungstenite::client::IntoClientRequest as _;
use tokio_tungstenite::tungstenite::{self, Message};

use super::daemon::BIN;

type Ws = tokio_tungstenite::WebSocketStream<tokio::net::TcpStream>;

async fn viewer(port: u16) -> Result<Ws, tungstenite::Error> {
    let stream = tokio::net::TcpStream::connect(("127.0.0.1", port)).await?;
    let mut request = format!("ws://127.0.0.1:{port}/").into_client_request()?;
    request.headers_mut().insert(
        "sec-websocket-protocol",
        tungstenite::http::HeaderValue::from_static("foxglove.sdk.v1"),
    );
    tokio_tungstenite::client_async(request, stream)
        .await
        .map(|(ws, _)| ws)
}

/// Subscribes to every channel advertised for `for_how_long` (or until
/// the stream ends); the number of messages read.
async fn subscribe_and_read(ws: &mut Ws, for_how_long: Duration) -> u64 {
    let until = tokio::time::Instant::now() + for_how_long;
    let (mut next_id, mut read) = (1u32, 0u64);
    loop {
        let got = tokio::time::timeout_at(until, ws.next()).await;
        let Ok(Some(Ok(message))) = got else {
            return read;
        };
        read += 1;
        if let Message::Text(text) = message {
            let v: Value = serde_json::from_str(&text).unwrap();
            if v["op"] == "advertise" {
                let subs: Vec<Value> = v["channels"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|c| {
                        next_id += 1;
                        json!({ "id": next_id, "channelId": c["id"] })
                    })
                    .collect();
                let m = json!({ "op": "subscribe", "subscriptions": subs });
                if ws.send(Message::Text(m.to_string().into())).await.is_err() {
                    return read;
                }
            }
        }
    }
}

fn vm_hwm_kib(pid: u32) -> Option<u64> {
    std::fs::read_to_string(format!("/proc/{pid}/status"))
        .ok()?
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))?
        .split_whitespace()
        .next()?
        .parse()
        .ok()
}

/// The first line of the HTTP answer to a WebSocket upgrade sent as the
/// user `uid` (through `setpriv`), with `query` in the URL.
fn upgrade_as(uid: &str, port: u16, query: &str) -> Option<String> {
    let setpriv = ["/usr/bin/setpriv", "/bin/setpriv"]
        .into_iter()
        .find(|p| std::path::Path::new(p).exists())?;
    let code = format!(
        "import socket\n\
         s = socket.create_connection(('127.0.0.1', {port}))\n\
         s.sendall(b'GET /{query} HTTP/1.1\\r\\nHost: x\\r\\nUpgrade: websocket\\r\\nConnection: Upgrade\\r\\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\\r\\nSec-WebSocket-Version: 13\\r\\nSec-WebSocket-Protocol: foxglove.sdk.v1\\r\\n\\r\\n')\n\
         print(s.recv(200).split(b'\\r\\n')[0].decode())\n"
    );
    // The system's Python: another user may not reach a per-user install.
    let python = ["/usr/bin/python3", "/bin/python3"]
        .into_iter()
        .find(|p| std::path::Path::new(p).exists())?;
    let out = Command::new(setpriv)
        .args([
            &format!("--reuid={uid}"),
            &format!("--regid={uid}"),
            "--clear-groups",
            python,
            "-c",
            &code,
        ])
        .output()
        .ok()?;
    out.status
        .success()
        .then(|| String::from_utf8_lossy(&out.stdout).trim().to_owned())
}

#[test]
fn the_live_view_caps_its_viewers_and_stays_small_while_a_mission_completes() {
    let dir = tempfile::tempdir().unwrap();
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let mut child = Command::new(BIN)
        .args(["run", "missions/lab-mockup.toml", "--out"])
        .arg(dir.path().join("run"))
        .args(["--live", &format!("127.0.0.1:{port}")])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let pid = child.id();
    // The token, from the line that says where the view is.
    let mut stderr = BufReader::new(child.stderr.take().unwrap());
    let token = loop {
        let mut line = String::new();
        assert!(
            stderr.read_line(&mut line).unwrap() > 0,
            "no live view line"
        );
        if let Some(rest) = line.split("?token=").nth(1) {
            break rest.trim().trim_end_matches(')').to_owned();
        }
    };
    std::thread::spawn(move || {
        let mut sink = String::new();
        while stderr.read_line(&mut sink).is_ok_and(|n| n > 0) {
            sink.clear();
        }
    });
    // Another user on loopback: refused without the token, admitted with it.
    let uid_check = if nix_is_root() {
        upgrade_as("65534", port, "").map(|without| {
            let with = upgrade_as("65534", port, &format!("?token={token}"));
            (without, with)
        })
    } else {
        None
    };
    match &uid_check {
        Some((without, with)) => {
            assert!(without.contains(" 403 "), "{without}");
            assert_eq!(with.as_deref(), Some("HTTP/1.1 101 Switching Protocols"));
        }
        None => eprintln!("skipped the other-user check: needs root, setpriv and python3"),
    }
    let sampler = std::thread::spawn(move || {
        let mut hwm = 0;
        while let Some(kib) = vm_hwm_kib(pid) {
            hwm = hwm.max(kib);
            std::thread::sleep(Duration::from_millis(20));
        }
        hwm
    });
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    let (admitted, refused, later) = rt.block_on(async {
        // The slot the other user's viewer held comes back once it left.
        tokio::time::sleep(Duration::from_millis(300)).await;
        let mut admitted = Vec::new();
        let mut refused = 0;
        for _ in 0..100 {
            match viewer(port).await {
                Ok(ws) => admitted.push(ws),
                Err(tungstenite::Error::Http(r)) if r.status() == 503 => refused += 1,
                Err(e) => panic!("a viewer: {e}"),
            }
        }
        let n = admitted.len();
        let mut tasks = Vec::new();
        for (i, mut ws) in admitted.into_iter().enumerate() {
            tasks.push(tokio::spawn(async move {
                if i % 2 == 0 {
                    // Reads for 20 s, then goes.
                    subscribe_and_read(&mut ws, Duration::from_secs(20)).await
                } else {
                    // Subscribes, then never reads again (the server cuts
                    // it off), and goes after 20 s.
                    let read = subscribe_and_read(&mut ws, Duration::from_secs(1)).await;
                    tokio::time::sleep(Duration::from_secs(19)).await;
                    read
                }
            }));
        }
        for t in tasks {
            t.await.unwrap();
        }
        tokio::time::sleep(Duration::from_millis(500)).await;
        // Their slots are free again.
        let later = viewer(port).await.is_ok();
        (n, refused, later)
    });
    let status = child.wait().unwrap();
    let hwm_kib = sampler.join().unwrap();
    eprintln!(
        "live view: {admitted} admitted, {refused} refused; `run` at most {:.1} MB resident",
        hwm_kib as f64 / 1024.0
    );
    assert_eq!((admitted, refused), (4, 96));
    assert!(later, "a viewer after the others left was refused");
    assert!(status.success(), "the mission did not complete: {status}");
    // 4 viewers' queues at 4 MiB each over `run`'s own 50-odd MB.
    assert!(hwm_kib < 100 * 1024, "{hwm_kib} KiB resident");
    let summary: Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("run/summary.json")).unwrap())
            .unwrap();
    assert_eq!(summary["outcome"], "completed");
}

fn nix_is_root() -> bool {
    use std::os::unix::fs::MetadataExt;
    std::fs::metadata("/proc/self").is_ok_and(|m| m.uid() == 0)
}
