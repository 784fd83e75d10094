//! The simulated controller's servers: RTDE (30004), the dashboard
//! (29999) and the script ports (30001–30003), each connection a task.

use std::collections::HashSet;
use std::sync::{Arc, Mutex, PoisonError};

use tokio::io::{AsyncBufReadExt, AsyncReadExt, AsyncWriteExt, BufReader};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::{broadcast, mpsc};
use tokio::task::JoinSet;

use crate::arm::ur::rtde::{
    self, Direction, FieldType, Package, REGISTERS, Recipe, Sender, SetupAnswer, Value,
};

use super::model::{Controller, Snapshot, UrModel, robot_mode, runtime, safety_mode};

/// The controller version the simulator reports (an e-Series, PolyScope 5.11).
pub const CONTROLLER_VERSION: (u32, u32, u32, u32) = (5, 11, 6, 108_949);
/// The longest dashboard line or script the simulator reads.
const MAX_LINE: u64 = 4096;
const MAX_SCRIPT: usize = 1 << 20;

/// Input registers held by some RTDE client's input recipe.
pub(crate) type Held = Arc<Mutex<HashSet<String>>>;

pub(crate) async fn serve_rtde(listener: TcpListener, model: UrModel, held: Held) {
    // Dropping the set (the server's task aborted) ends every connection.
    let mut connections = JoinSet::new();
    loop {
        tokio::select! {
            accepted = listener.accept() => {
                let Ok((stream, _)) = accepted else { continue };
                let _ = stream.set_nodelay(true);
                connections.spawn(rtde_connection(stream, model.clone(), held.clone()));
            }
            Some(_) = connections.join_next(), if !connections.is_empty() => {}
        }
    }
}

struct OutputRecipe {
    recipe: Recipe,
    names: Vec<String>,
    every_cycles: u64,
}

struct InputRecipe {
    recipe: Recipe,
    names: Vec<String>,
}

/// The value of output field `name` in `s`.
fn output_value(s: &Snapshot, name: &str, t: FieldType) -> Value {
    let reg = |prefix: &str| {
        name.strip_prefix(prefix)
            .and_then(|n| n.parse::<usize>().ok())
            .filter(|n| *n < REGISTERS as usize)
    };
    match name {
        "timestamp" => Value::Double(s.cycle as f64 * super::model::CYCLE_S),
        "actual_q" => Value::Vector6d(s.q),
        "actual_qd" => Value::Vector6d(s.qd),
        "target_q" => Value::Vector6d(s.target_q),
        "target_qd" => Value::Vector6d(s.target_qd),
        "actual_TCP_pose" | "target_TCP_pose" => Value::Vector6d(s.tcp_pose),
        "robot_mode" => Value::Int32(s.robot_mode),
        "safety_mode" | "safety_status" => Value::Int32(s.safety_mode),
        "safety_status_bits" => Value::Uint32(s.safety_status_bits),
        "robot_status_bits" => Value::Uint32(s.robot_status_bits),
        "runtime_state" => Value::Uint32(s.runtime_state),
        "joint_mode" => Value::Vector6Int32(
            [if s.robot_mode == robot_mode::RUNNING {
                253
            } else {
                236
            }; 6],
        ),
        "speed_scaling" | "target_speed_fraction" => Value::Double(1.0),
        "actual_main_voltage" | "actual_robot_voltage" => Value::Double(48.0),
        _ => {
            if let Some(n) = reg("output_int_register_") {
                Value::Int32(s.output_int[n])
            } else if let Some(n) = reg("output_double_register_") {
                Value::Double(s.output_double[n])
            } else if let Some(n) = reg("input_int_register_") {
                Value::Int32(s.input_int[n])
            } else if let Some(n) = reg("input_double_register_") {
                Value::Double(s.input_double[n])
            } else {
                Value::zero(t)
            }
        }
    }
}

/// Writes one input field into the controller (locked by the caller for
/// the whole package).
fn write_input(c: &mut Controller, name: &str, value: &Value) {
    let reg = |prefix: &str| {
        name.strip_prefix(prefix)
            .and_then(|n| n.parse::<usize>().ok())
            .filter(|n| *n < REGISTERS as usize)
    };
    match value {
        Value::Int32(v) => {
            if let Some(n) = reg("input_int_register_") {
                c.input_int[n] = *v;
            }
        }
        Value::Double(v) => {
            if let Some(n) = reg("input_double_register_") {
                c.input_double[n] = *v;
            }
        }
        _ => {}
    }
}

/// The registers a fieldbus owns when that fault is on.
fn fieldbus_owns(name: &str) -> bool {
    ["input_int_register_", "input_double_register_"]
        .iter()
        .filter_map(|p| name.strip_prefix(p))
        .filter_map(|n| n.parse::<u32>().ok())
        .any(|n| n < 24)
}

async fn rtde_connection(stream: TcpStream, model: UrModel, held: Held) {
    let (mut rd, mut wr) = stream.into_split();
    let (in_tx, mut in_rx) = mpsc::channel::<Result<Package, rtde::ReadError>>(64);
    let reader = AbortOnDrop(tokio::spawn(async move {
        loop {
            let p = rtde::read_package(&mut rd, Sender::Client).await;
            let end = p.is_err();
            if in_tx.send(p).await.is_err() || end {
                break;
            }
        }
    }));
    let mut generation = model.generation.subscribe();
    let mut snapshots = model.snapshots.subscribe();
    let mut messages = model.messages.subscribe();
    let mut outputs: Vec<OutputRecipe> = Vec::new();
    let mut inputs: Vec<InputRecipe> = Vec::new();
    let mut mine: Vec<String> = Vec::new();
    let mut started = false;
    let mut version_ok = false;
    loop {
        let mut out = Vec::new();
        tokio::select! {
            biased;
            _ = generation.changed() => break,
            p = in_rx.recv() => {
                let Some(Ok(p)) = p else { break };
                match p {
                    Package::RequestProtocolVersion { version } => {
                        version_ok = version == rtde::PROTOCOL_VERSION;
                        push(&mut out, Package::ProtocolVersionAccepted { accepted: version_ok });
                    }
                    Package::GetControllerVersion => {
                        let (major, minor, bugfix, build) = CONTROLLER_VERSION;
                        push(&mut out, Package::ControllerVersion { major, minor, bugfix, build });
                    }
                    Package::SetupOutputs { frequency_hz, names } => {
                        let answers: Vec<SetupAnswer> = names
                            .iter()
                            .map(|n| rtde::field_type(n, Direction::Output)
                                .map_or(SetupAnswer::NotFound, SetupAnswer::Type))
                            .collect();
                        let ok = version_ok && !names.is_empty()
                            && frequency_hz > 0.0 && frequency_hz <= 500.0
                            && answers.iter().all(|a| matches!(a, SetupAnswer::Type(_)));
                        let recipe_id = if ok { outputs.len() as u8 + 1 } else { 0 };
                        tracing::debug!(
                            target: "ur_sim",
                            "RTDE setup outputs at {frequency_hz} Hz, recipe {recipe_id}: {}",
                            names.iter().zip(&answers).map(|(n, a)| format!("{n}={}", a.as_str())).collect::<Vec<_>>().join(",")
                        );
                        if ok {
                            let types = answers.iter().filter_map(|a| match a {
                                SetupAnswer::Type(t) => Some(*t),
                                _ => None,
                            }).collect();
                            outputs.push(OutputRecipe {
                                recipe: Recipe { id: recipe_id, types },
                                names,
                                every_cycles: (500.0 / frequency_hz).round().max(1.0) as u64,
                            });
                        }
                        push(&mut out, Package::SetupReply { direction: Direction::Output, recipe_id, answers });
                    }
                    Package::SetupInputs { names } => {
                        let fieldbus = model.lock().faults.fieldbus_registers;
                        let answers: Vec<SetupAnswer> = {
                            let h = held.lock().unwrap_or_else(PoisonError::into_inner);
                            names.iter().map(|n| match rtde::field_type(n, Direction::Input) {
                                None => SetupAnswer::NotFound,
                                // A client may use its own registers in several recipes.
                                Some(_) if (fieldbus && fieldbus_owns(n)) || (h.contains(n) && !mine.contains(n)) => SetupAnswer::InUse,
                                Some(t) => SetupAnswer::Type(t),
                            }).collect()
                        };
                        let ok = version_ok && !names.is_empty()
                            && answers.iter().all(|a| matches!(a, SetupAnswer::Type(_)));
                        let recipe_id = if ok { inputs.len() as u8 + 1 } else { 0 };
                        tracing::debug!(
                            target: "ur_sim",
                            "RTDE setup inputs, recipe {recipe_id}: {}",
                            names.iter().zip(&answers).map(|(n, a)| format!("{n}={}", a.as_str())).collect::<Vec<_>>().join(",")
                        );
                        if ok {
                            let mut h = held.lock().unwrap_or_else(PoisonError::into_inner);
                            for n in &names {
                                if n.contains("_register_") && h.insert(n.clone()) {
                                    mine.push(n.clone());
                                }
                            }
                            let types = answers.iter().filter_map(|a| match a {
                                SetupAnswer::Type(t) => Some(*t),
                                _ => None,
                            }).collect();
                            inputs.push(InputRecipe { recipe: Recipe { id: recipe_id, types }, names });
                        }
                        push(&mut out, Package::SetupReply { direction: Direction::Input, recipe_id, answers });
                    }
                    Package::Start => {
                        // From the next cycle on, not the ones before.
                        snapshots = snapshots.resubscribe();
                        started = !outputs.is_empty() || !inputs.is_empty();
                        push(&mut out, Package::Accepted { kind: rtde::kind::START, accepted: started });
                    }
                    Package::Pause => {
                        started = false;
                        push(&mut out, Package::Accepted { kind: rtde::kind::PAUSE, accepted: true });
                    }
                    Package::Data { recipe_id, payload } => {
                        let found = inputs.iter().find(|r| r.recipe.id == recipe_id);
                        match found.map(|r| (r, r.recipe.decode(recipe_id, &payload))) {
                            Some((r, Ok(values))) => {
                                // One package is applied whole, between two
                                // controller cycles, as a controller applies
                                // it: a cycle that ran between its fields
                                // took a new set point's sequence with the
                                // last one's joints.
                                let mut c = model.lock();
                                for (name, value) in r.names.iter().zip(&values) {
                                    write_input(&mut c, name, value);
                                }
                                drop(c);
                                model.input_arrived();
                            }
                            Some((_, Err(e))) => push(&mut out, text(format!("input package: {e}"), 1)),
                            None => push(&mut out, text(format!("input package for unknown recipe {recipe_id}"), 1)),
                        }
                    }
                    other => push(&mut out, text(format!("unexpected package `{}`", other.kind() as char), 1)),
                }
            }
            received = snapshots.recv(), if started => {
                // Every cycle since the last one sent, in order: a burst the
                // model ran to catch up goes out as that many packages.
                let mut next = Some(received);
                let mut closed = false;
                while let Some(received) = next.take() {
                    match received {
                        Ok(s) => data_packages(&mut out, &outputs, &s),
                        // Over the backlog behind: those cycles are lost to
                        // this client, as to a real controller's.
                        Err(broadcast::error::RecvError::Lagged(n)) => {
                            tracing::debug!(target: "ur_sim", "an RTDE client fell {n} cycles behind");
                        }
                        Err(broadcast::error::RecvError::Closed) => closed = true,
                    }
                    next = match snapshots.try_recv() {
                        Ok(s) => Some(Ok(s)),
                        Err(broadcast::error::TryRecvError::Lagged(n)) => Some(Err(broadcast::error::RecvError::Lagged(n))),
                        Err(_) => None,
                    };
                }
                if closed {
                    break;
                }
            }
            m = messages.recv() => {
                if let Ok((message, level)) = m {
                    push(&mut out, text(message, level));
                }
            }
        }
        if !out.is_empty() && wr.write_all(&out).await.is_err() {
            break;
        }
    }
    drop(reader);
    let mut h = held.lock().unwrap_or_else(PoisonError::into_inner);
    for n in mine {
        h.remove(&n);
    }
}

/// The data packages of the outputs due at snapshot `s`'s cycle.
fn data_packages(out: &mut Vec<u8>, outputs: &[OutputRecipe], s: &Snapshot) {
    for o in outputs {
        if !s.cycle.is_multiple_of(o.every_cycles) {
            continue;
        }
        let values: Vec<Value> = o
            .names
            .iter()
            .zip(&o.recipe.types)
            .map(|(n, t)| output_value(s, n, *t))
            .collect();
        if let Ok(p) = o.recipe.encode(&values) {
            push(out, p);
        }
    }
}

/// Aborts its task when dropped.
struct AbortOnDrop(tokio::task::JoinHandle<()>);

impl Drop for AbortOnDrop {
    fn drop(&mut self) {
        self.0.abort();
    }
}

fn text(message: String, level: u8) -> Package {
    Package::Text {
        message,
        source: "ur-sim".into(),
        level: rtde::MessageLevel::from_u8(level),
    }
}

fn push(out: &mut Vec<u8>, p: Package) {
    if let Ok(bytes) = p.encode() {
        out.extend_from_slice(&bytes);
    }
}

pub(crate) async fn serve_dashboard(listener: TcpListener, model: UrModel) {
    // Dropping the set (the server's task aborted) ends every connection.
    let mut connections = JoinSet::new();
    loop {
        tokio::select! {
            accepted = listener.accept() => {
                let Ok((stream, _)) = accepted else { continue };
                connections.spawn(dashboard_connection(stream, model.clone()));
            }
            Some(_) = connections.join_next(), if !connections.is_empty() => {}
        }
    }
}

async fn dashboard_connection(stream: TcpStream, model: UrModel) {
    let (rd, mut wr) = stream.into_split();
    let mut rd = BufReader::new(rd);
    let mut generation = model.generation.subscribe();
    if wr
        .write_all(b"Connected: Universal Robots Dashboard Server\n")
        .await
        .is_err()
    {
        return;
    }
    loop {
        let mut line = Vec::new();
        let read = tokio::select! {
            _ = generation.changed() => return,
            r = read_line(&mut rd, &mut line, MAX_LINE) => r,
        };
        match read {
            Ok(0) | Err(_) => return,
            Ok(_) => {}
        }
        let command = String::from_utf8_lossy(&line).trim().to_owned();
        let (reply, close) = dashboard_reply(&model, &command);
        if wr.write_all(format!("{reply}\n").as_bytes()).await.is_err() || close {
            return;
        }
    }
}

/// One line of at most `max` bytes (a longer one comes in pieces).
async fn read_line<R: tokio::io::AsyncBufRead + Unpin>(
    rd: &mut R,
    line: &mut Vec<u8>,
    max: u64,
) -> std::io::Result<usize> {
    let mut limited = rd.take(max);
    limited.read_until(b'\n', line).await
}

fn mode_name(mode: i32) -> &'static str {
    match mode {
        -1 => "NO_CONTROLLER",
        0 => "DISCONNECTED",
        1 => "CONFIRM_SAFETY",
        2 => "BOOTING",
        3 => "POWER_OFF",
        4 => "POWER_ON",
        5 => "IDLE",
        6 => "BACKDRIVE",
        7 => "RUNNING",
        _ => "UNKNOWN",
    }
}

/// The dashboard server's answer to one command line, and whether it
/// closes the connection.
pub(crate) fn dashboard_reply(model: &UrModel, command: &str) -> (String, bool) {
    let mut c = model.lock();
    let local = c.faults.local_mode;
    let lower = command.to_ascii_lowercase();
    let refused_local =
        |what: &str| format!("Failed to execute: {what}: the robot is in local control");
    let reply = match lower.as_str() {
        "polyscopeversion" => {
            let (a, b, cc, d) = CONTROLLER_VERSION;
            format!("URSoftware {a}.{b}.{cc}.{d} (Mar 10 2023)")
        }
        "get serial number" => "20205500000".to_owned(),
        "get robot model" => "UR5".to_owned(),
        "robotmode" => format!("Robotmode: {}", mode_name(c.robot_mode)),
        "safetystatus" | "safetymode" => {
            let name = match c.safety_mode {
                safety_mode::PROTECTIVE_STOP => "PROTECTIVE_STOP",
                safety_mode::ROBOT_EMERGENCY_STOP => "ROBOT_EMERGENCY_STOP",
                _ => "NORMAL",
            };
            format!("Safetystatus: {name}")
        }
        "is in remote control" => (!local).to_string(),
        "running" => format!("Program running: {}", c.runtime_state == runtime::PLAYING),
        "programstate" => {
            let state = match c.runtime_state {
                runtime::PLAYING => "PLAYING",
                runtime::PAUSED => "PAUSED",
                _ => "STOPPED",
            };
            format!("{state} {}", c.loaded_program)
        }
        "power on" if local => refused_local("power on"),
        "power on" => {
            if c.safety_mode == safety_mode::ROBOT_EMERGENCY_STOP {
                "Failed to execute: power on: the robot is emergency stopped".to_owned()
            } else {
                if c.robot_mode == robot_mode::POWER_OFF {
                    c.robot_mode = robot_mode::IDLE;
                }
                "Powering on".to_owned()
            }
        }
        "power off" => {
            c.stop_program();
            c.robot_mode = robot_mode::POWER_OFF;
            "Powering off".to_owned()
        }
        "brake release" if local => refused_local("brake release"),
        "brake release" => {
            if c.robot_mode == robot_mode::IDLE || c.robot_mode == robot_mode::RUNNING {
                c.robot_mode = robot_mode::RUNNING;
                "Brake releasing".to_owned()
            } else {
                "Failed to execute: brake release: the robot is not powered on".to_owned()
            }
        }
        "unlock protective stop" => {
            let hold = c.protective_stop_hold;
            match c.protective_stop_at {
                Some(at) if c.safety_mode == safety_mode::PROTECTIVE_STOP => {
                    if at.elapsed() < hold {
                        format!(
                            "Cannot unlock protective stop until {}s after occurrence. Always inspect cause of protective stop before unlocking",
                            hold.as_secs()
                        )
                    } else {
                        c.safety_mode = safety_mode::NORMAL;
                        c.protective_stop_at = None;
                        "Protective stop releasing".to_owned()
                    }
                }
                _ => "Protective stop releasing".to_owned(),
            }
        }
        "close safety popup" => "closing safety popup".to_owned(),
        "close popup" => "closing popup".to_owned(),
        "stop" if local => refused_local("stop"),
        "stop" => {
            if c.program.is_some() || c.runtime_state != runtime::STOPPED {
                c.stop_program();
                "Stopped".to_owned()
            } else {
                "Failed to execute: stop".to_owned()
            }
        }
        "play" if local => refused_local("play"),
        "play" => {
            if c.program.is_some() && c.can_move_but_paused() {
                c.runtime_state = runtime::PLAYING;
                "Starting program".to_owned()
            } else {
                "Failed to execute: play".to_owned()
            }
        }
        "pause" => {
            if c.runtime_state == runtime::PLAYING {
                c.runtime_state = runtime::PAUSED;
                c.motion = super::model::Motion::Stop(4.0);
                "Pausing program".to_owned()
            } else {
                "Failed to execute: pause".to_owned()
            }
        }
        "quit" => return ("Disconnected".to_owned(), true),
        "shutdown" => return ("Shutting down".to_owned(), true),
        _ if lower.starts_with("load ") => {
            let file = command[5..].trim();
            format!("File not found: {file}")
        }
        _ => format!("could not understand: '{command}'"),
    };
    (reply, false)
}

pub(crate) async fn serve_script(listener: TcpListener, model: UrModel) {
    // Dropping the set (the server's task aborted) ends every connection.
    let mut connections = JoinSet::new();
    loop {
        tokio::select! {
            accepted = listener.accept() => {
                let Ok((stream, _)) = accepted else { continue };
                connections.spawn(script_connection(stream, model.clone()));
            }
            Some(_) = connections.join_next(), if !connections.is_empty() => {}
        }
    }
}

/// Reads programs: a `def name():` line through the `end` at column 0
/// that closes it, or everything up to the end of the connection.
async fn script_connection(stream: TcpStream, model: UrModel) {
    let mut rd = BufReader::new(stream);
    let mut generation = model.generation.subscribe();
    let mut program = String::new();
    loop {
        let mut line = Vec::new();
        let read = tokio::select! {
            _ = generation.changed() => return,
            r = read_line(&mut rd, &mut line, MAX_LINE * 16) => r,
        };
        let n = read.unwrap_or(0);
        let text = String::from_utf8_lossy(&line);
        if n > 0 {
            if program.is_empty() && text.trim().is_empty() {
                continue;
            }
            program.push_str(&text);
            if !text.ends_with('\n') {
                program.push('\n');
            }
        }
        let closed = n > 0 && text.trim_end() == "end";
        if (closed || n == 0) && !program.trim().is_empty() {
            if program.len() > MAX_SCRIPT {
                model.message("script refused: longer than 1 MiB".to_owned(), 1);
            } else {
                model.receive_program(&program);
            }
            program.clear();
        }
        if n == 0 {
            return;
        }
    }
}
