//! The RTDE client: the handshake (protocol version, controller version,
//! output and input recipes, start), then a reader task that publishes
//! every state package and a writer task that sends input packages, so a
//! set point or a stop goes out from any task, even from a `Drop`.

use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

use tokio::io::AsyncWriteExt;
use tokio::net::TcpStream;
use tokio::net::tcp::{OwnedReadHalf, OwnedWriteHalf};
use tokio::sync::{mpsc, watch};
use tokio::time::Instant;

use crate::{Device, Error, Result};

use super::rtde::{
    self, Direction, MessageLevel, Package, ReadError, Recipe, Sender, SetupAnswer, Value,
};
use super::script;

/// The controller's state as one output package reports it.
#[derive(Debug, Clone, PartialEq)]
pub struct ControllerState {
    pub timestamp_s: f64,
    pub actual_q: [f64; 6],
    pub actual_qd: [f64; 6],
    pub target_q: [f64; 6],
    pub robot_mode: i32,
    pub safety_mode: i32,
    pub safety_status_bits: u32,
    pub runtime_state: u32,
    /// Our program's state and the sequence number it took last.
    pub program_state: i32,
    pub program_sequence: i32,
    /// When the package arrived.
    pub received: Instant,
    /// Packages received so far.
    pub count: u64,
}

/// What the reader task publishes.
#[derive(Debug, Clone)]
pub enum LinkState {
    /// Not yet a package.
    Waiting,
    Up(Arc<ControllerState>),
    /// The link is gone; why.
    Down(String),
}

/// Output fields, in recipe order; the two program registers follow.
const OUTPUT_FIELDS: [&str; 8] = [
    "timestamp",
    "actual_q",
    "actual_qd",
    "target_q",
    "robot_mode",
    "safety_mode",
    "safety_status_bits",
    "runtime_state",
];

/// Encodes one input package and queues it for the writer.
fn queue_input(
    input: &Recipe,
    writer: &mpsc::UnboundedSender<Vec<u8>>,
    addr: SocketAddr,
    command: i32,
    sequence: i32,
    q: [f64; 6],
) -> Result<()> {
    let mut values = vec![Value::Int32(command), Value::Int32(sequence)];
    values.extend(q.iter().map(|v| Value::Double(*v)));
    let p = input
        .encode(&values)
        .map_err(|e| Error::rejected(Device::Arm, format!("RTDE {addr}: {e}")).with_cause(e))?;
    let bytes = p
        .encode()
        .map_err(|e| Error::rejected(Device::Arm, format!("RTDE {addr}: {e}")).with_cause(e))?;
    writer
        .send(bytes)
        .map_err(|_| Error::disconnected(Device::Arm, format!("RTDE {addr}: the link is closed")))
}

/// A link's input side, usable from any thread: the writer queue, the
/// input recipe and the newest state (for the program's sequence).
#[derive(Debug, Clone)]
pub struct InputSender {
    addr: SocketAddr,
    input: Recipe,
    writer: mpsc::UnboundedSender<Vec<u8>>,
    state: watch::Receiver<LinkState>,
}

impl InputSender {
    /// Queues `command` with the sequence the program last took. Never
    /// blocks.
    pub fn send_command(&self, command: i32) -> Result<()> {
        let sequence = match &*self.state.borrow() {
            LinkState::Up(s) => s.program_sequence,
            _ => 0,
        };
        queue_input(
            &self.input,
            &self.writer,
            self.addr,
            command,
            sequence,
            [0.0; 6],
        )
    }
}

/// A started RTDE connection.
#[derive(Debug)]
pub struct RtdeLink {
    pub addr: SocketAddr,
    pub controller_version: [u32; 4],
    pub frequency_hz: f64,
    input: Recipe,
    writer: mpsc::UnboundedSender<Vec<u8>>,
    pub state: watch::Receiver<LinkState>,
    tasks: [tokio::task::JoinHandle<()>; 2],
}

impl Drop for RtdeLink {
    fn drop(&mut self) {
        for t in &self.tasks {
            t.abort();
        }
    }
}

/// Reads the next package that is not a text message (those are logged
/// at their level), within `timeout`.
async fn next_reply(
    rd: &mut OwnedReadHalf,
    addr: SocketAddr,
    timeout: Duration,
    waiting_for: &str,
) -> Result<Package> {
    let deadline = Instant::now() + timeout;
    loop {
        let p = tokio::time::timeout_at(deadline, rtde::read_package(rd, Sender::Controller))
            .await
            .map_err(|_| {
                Error::timeout(
                    Device::Arm,
                    format!("RTDE {addr}: no answer to {waiting_for} within {timeout:?}"),
                )
            })?
            .map_err(|e| read_error(addr, waiting_for, e))?;
        match p {
            Package::Text {
                message,
                source,
                level,
            } => log_text(&message, &source, level),
            p => return Ok(p),
        }
    }
}

fn read_error(addr: SocketAddr, what: &str, e: ReadError) -> Error {
    match e {
        ReadError::Bad(bad) => Error::fault(
            Device::Arm,
            format!("RTDE {addr}: a bad package while waiting for {what}: {bad}"),
        )
        .with_cause(bad),
        ReadError::Closed => Error::disconnected(
            Device::Arm,
            format!("RTDE {addr}: the controller closed the connection (waiting for {what})"),
        ),
        ReadError::Io(io) => {
            Error::disconnected(Device::Arm, format!("RTDE {addr}: reading {what}")).with_cause(io)
        }
    }
}

pub(crate) fn log_text(message: &str, source: &str, level: MessageLevel) {
    match level {
        MessageLevel::Exception | MessageLevel::Error => {
            tracing::error!(target: "ur", "controller ({source}): {message}")
        }
        MessageLevel::Warning => tracing::warn!(target: "ur", "controller ({source}): {message}"),
        _ => tracing::info!(target: "ur", "controller ({source}): {message}"),
    }
}

async fn send(wr: &mut OwnedWriteHalf, addr: SocketAddr, p: &Package) -> Result<()> {
    let bytes = p.encode().map_err(|e| {
        Error::rejected(Device::Arm, format!("RTDE {addr}: cannot encode: {e}")).with_cause(e)
    })?;
    wr.write_all(&bytes).await.map_err(|e| {
        Error::disconnected(
            Device::Arm,
            format!("RTDE {addr}: sending `{}`", p.kind() as char),
        )
        .with_cause(e)
    })
}

/// What the controller answered for a recipe's fields.
fn check_setup(
    addr: SocketAddr,
    direction: Direction,
    names: &[String],
    reply: Package,
) -> Result<Recipe> {
    let what = match direction {
        Direction::Output => "outputs",
        Direction::Input => "inputs",
    };
    let Package::SetupReply {
        recipe_id, answers, ..
    } = reply
    else {
        return Err(Error::fault(
            Device::Arm,
            format!(
                "RTDE {addr}: setting up the {what}: answered with a `{}` package",
                reply.kind() as char
            ),
        ));
    };
    if answers.len() != names.len() {
        return Err(Error::fault(
            Device::Arm,
            format!(
                "RTDE {addr}: setting up the {what}: {} answers for {} fields",
                answers.len(),
                names.len()
            ),
        ));
    }
    let mut types = Vec::new();
    for (name, answer) in names.iter().zip(&answers) {
        match answer {
            SetupAnswer::Type(t) if rtde::field_type(name, direction) == Some(*t) => types.push(*t),
            SetupAnswer::Type(t) => {
                return Err(Error::fault(
                    Device::Arm,
                    format!(
                        "RTDE {addr}: field `{name}` is {t} on this controller, not {:?}",
                        rtde::field_type(name, direction)
                    ),
                ));
            }
            SetupAnswer::NotFound => {
                return Err(Error::rejected(
                    Device::Arm,
                    format!("RTDE {addr}: the controller has no {what} field `{name}` (NOT_FOUND)"),
                ));
            }
            SetupAnswer::InUse => {
                return Err(Error::rejected(
                    Device::Arm,
                    format!(
                        "RTDE {addr}: input `{name}` is IN_USE by a fieldbus or another RTDE client \
                         (set arm.upper_registers = true to use registers 24-47)"
                    ),
                ));
            }
            SetupAnswer::Other(w) => {
                return Err(Error::fault(
                    Device::Arm,
                    format!("RTDE {addr}: field `{name}`: unknown answer `{w}`"),
                ));
            }
        }
    }
    if recipe_id == 0 {
        return Err(Error::rejected(
            Device::Arm,
            format!("RTDE {addr}: the controller refused the {what} recipe"),
        ));
    }
    Ok(Recipe {
        id: recipe_id,
        types,
    })
}

impl RtdeLink {
    /// Connects and runs the whole handshake; `reg_offset` is 0 or 24.
    pub async fn connect(addr: SocketAddr, reg_offset: u32, timeout: Duration) -> Result<Self> {
        let stream = tokio::time::timeout(timeout, TcpStream::connect(addr))
            .await
            .map_err(|_| {
                Error::timeout(
                    Device::Arm,
                    format!("RTDE {addr}: no connection within {timeout:?}"),
                )
            })?
            .map_err(|e| {
                Error::disconnected(Device::Arm, format!("RTDE {addr}: connect")).with_cause(e)
            })?;
        let _ = stream.set_nodelay(true);
        let (mut rd, mut wr) = stream.into_split();

        send(
            &mut wr,
            addr,
            &Package::RequestProtocolVersion {
                version: rtde::PROTOCOL_VERSION,
            },
        )
        .await?;
        match next_reply(&mut rd, addr, timeout, "the protocol version").await? {
            Package::ProtocolVersionAccepted { accepted: true } => {}
            Package::ProtocolVersionAccepted { accepted: false } => {
                return Err(Error::rejected(
                    Device::Arm,
                    format!("RTDE {addr}: the controller refused protocol version 2"),
                ));
            }
            p => return Err(unexpected(addr, "the protocol version", &p)),
        }

        send(&mut wr, addr, &Package::GetControllerVersion).await?;
        let version = match next_reply(&mut rd, addr, timeout, "the controller version").await? {
            Package::ControllerVersion {
                major,
                minor,
                bugfix,
                build,
            } => [major, minor, bugfix, build],
            p => return Err(unexpected(addr, "the controller version", &p)),
        };
        let frequency_hz = match version[0] {
            3 => 125.0,
            5..=10 => 500.0,
            _ => {
                return Err(Error::rejected(
                    Device::Arm,
                    format!(
                        "RTDE {addr}: controller version {}.{}.{}.{} is not one this driver knows \
                         (CB3 3.x, e-Series 5.x)",
                        version[0], version[1], version[2], version[3]
                    ),
                ));
            }
        };

        let out_names: Vec<String> = OUTPUT_FIELDS
            .iter()
            .map(|s| s.to_string())
            .chain([
                format!(
                    "output_int_register_{}",
                    reg_offset + script::output_int::STATE
                ),
                format!(
                    "output_int_register_{}",
                    reg_offset + script::output_int::SEQUENCE
                ),
            ])
            .collect();
        send(
            &mut wr,
            addr,
            &Package::SetupOutputs {
                frequency_hz,
                names: out_names.clone(),
            },
        )
        .await?;
        let reply = next_reply(&mut rd, addr, timeout, "the output setup").await?;
        let output = check_setup(addr, Direction::Output, &out_names, reply)?;

        let in_names: Vec<String> = [
            format!(
                "input_int_register_{}",
                reg_offset + script::input_int::COMMAND
            ),
            format!(
                "input_int_register_{}",
                reg_offset + script::input_int::SEQUENCE
            ),
        ]
        .into_iter()
        .chain(
            script::SETPOINT_DOUBLES.map(|n| format!("input_double_register_{}", reg_offset + n)),
        )
        .collect();
        send(
            &mut wr,
            addr,
            &Package::SetupInputs {
                names: in_names.clone(),
            },
        )
        .await?;
        let reply = next_reply(&mut rd, addr, timeout, "the input setup").await?;
        let input = check_setup(addr, Direction::Input, &in_names, reply)?;

        send(&mut wr, addr, &Package::Start).await?;
        match next_reply(&mut rd, addr, timeout, "start").await? {
            Package::Accepted { accepted: true, .. } => {}
            Package::Accepted {
                accepted: false, ..
            } => {
                return Err(Error::rejected(
                    Device::Arm,
                    format!("RTDE {addr}: the controller refused to start"),
                ));
            }
            p => return Err(unexpected(addr, "start", &p)),
        }

        let (state_tx, state) = watch::channel(LinkState::Waiting);
        let reader = tokio::spawn(read_states(rd, addr, output, state_tx));
        let (writer, mut queue) = mpsc::unbounded_channel::<Vec<u8>>();
        let write_task = tokio::spawn(async move {
            while let Some(bytes) = queue.recv().await {
                if wr.write_all(&bytes).await.is_err() {
                    break;
                }
            }
        });
        Ok(Self {
            addr,
            controller_version: version,
            frequency_hz,
            input,
            writer,
            state,
            tasks: [reader, write_task],
        })
    }

    /// Queues one input package: `command`, `sequence`, the set point.
    /// Never blocks (usable from `Drop`).
    pub fn send_input(&self, command: i32, sequence: i32, q: [f64; 6]) -> Result<()> {
        queue_input(&self.input, &self.writer, self.addr, command, sequence, q)
    }

    /// What sends this link's inputs from any thread (the arm's stop line).
    pub fn input_sender(&self) -> InputSender {
        InputSender {
            addr: self.addr,
            input: self.input.clone(),
            writer: self.writer.clone(),
            state: self.state.clone(),
        }
    }

    /// The newest state, or why there is none.
    pub fn latest(&self) -> Result<Arc<ControllerState>> {
        match &*self.state.borrow() {
            LinkState::Up(s) => Ok(s.clone()),
            LinkState::Waiting => Err(Error::timeout(
                Device::Arm,
                format!("RTDE {}: no state package yet", self.addr),
            )),
            LinkState::Down(why) => Err(Error::disconnected(
                Device::Arm,
                format!("RTDE {}: {why}", self.addr),
            )),
        }
    }

    pub fn is_down(&self) -> bool {
        matches!(&*self.state.borrow(), LinkState::Down(_))
    }

    /// The next state package after the one last seen through `rx`,
    /// within `timeout`.
    pub async fn next_state(
        rx: &mut watch::Receiver<LinkState>,
        addr: SocketAddr,
        timeout: Duration,
    ) -> Result<Arc<ControllerState>> {
        match tokio::time::timeout(timeout, rx.changed()).await {
            Err(_) => {
                return Err(Error::timeout(
                    Device::Arm,
                    format!("RTDE {addr}: no state package for {timeout:?}"),
                ));
            }
            Ok(Err(_)) => {
                return Err(Error::disconnected(
                    Device::Arm,
                    format!("RTDE {addr}: the link's reader ended"),
                ));
            }
            Ok(Ok(())) => {}
        }
        match &*rx.borrow_and_update() {
            LinkState::Up(s) => Ok(s.clone()),
            LinkState::Waiting => Err(Error::timeout(
                Device::Arm,
                format!("RTDE {addr}: no state package yet"),
            )),
            LinkState::Down(why) => Err(Error::disconnected(
                Device::Arm,
                format!("RTDE {addr}: {why}"),
            )),
        }
    }
}

fn unexpected(addr: SocketAddr, what: &str, p: &Package) -> Error {
    Error::fault(
        Device::Arm,
        format!(
            "RTDE {addr}: waiting for {what}, the controller sent a `{}` package",
            p.kind() as char
        ),
    )
}

fn state_of(values: &[Value], count: u64) -> Option<ControllerState> {
    let v6 = |i: usize| match values.get(i) {
        Some(Value::Vector6d(v)) => Some(*v),
        _ => None,
    };
    let i32_at = |i: usize| match values.get(i) {
        Some(Value::Int32(v)) => Some(*v),
        _ => None,
    };
    let u32_at = |i: usize| match values.get(i) {
        Some(Value::Uint32(v)) => Some(*v),
        _ => None,
    };
    Some(ControllerState {
        timestamp_s: match values.first() {
            Some(Value::Double(t)) => *t,
            _ => return None,
        },
        actual_q: v6(1)?,
        actual_qd: v6(2)?,
        target_q: v6(3)?,
        robot_mode: i32_at(4)?,
        safety_mode: i32_at(5)?,
        safety_status_bits: u32_at(6)?,
        runtime_state: u32_at(7)?,
        program_state: i32_at(8)?,
        program_sequence: i32_at(9)?,
        received: Instant::now(),
        count,
    })
}

async fn read_states(
    mut rd: OwnedReadHalf,
    addr: SocketAddr,
    output: Recipe,
    state: watch::Sender<LinkState>,
) {
    let mut count = 0u64;
    let why = loop {
        match rtde::read_package(&mut rd, Sender::Controller).await {
            Ok(Package::Data { recipe_id, payload }) => match output.decode(recipe_id, &payload) {
                Ok(values) => {
                    count += 1;
                    match state_of(&values, count) {
                        Some(s) => {
                            tracing::trace!(target: "ur", "state {count}");
                            state.send_replace(LinkState::Up(Arc::new(s)));
                        }
                        None => break "a state package's values do not fit the recipe".to_owned(),
                    }
                }
                Err(e) => break format!("a bad state package: {e}"),
            },
            Ok(Package::Text {
                message,
                source,
                level,
            }) => log_text(&message, &source, level),
            Ok(p) => {
                tracing::debug!(target: "ur", "RTDE {addr}: ignored a `{}` package", p.kind() as char)
            }
            Err(ReadError::Closed) => break "the controller closed the connection".to_owned(),
            Err(ReadError::Io(e)) => break format!("reading: {e}"),
            Err(ReadError::Bad(e)) => break format!("a bad package: {e}"),
        }
    };
    tracing::warn!(target: "ur", "RTDE {addr}: link down: {why}");
    state.send_replace(LinkState::Down(why));
}
