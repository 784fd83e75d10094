//! The driver's link to the gripper: one task owns the connection and
//! runs each request to its end (a whole command written, a whole status
//! read), so a caller that drops its future never leaves half a line or
//! half a frame on the wire, nor a reply that the next request would take
//! for its own.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

use async_trait::async_trait;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;
use tokio::sync::{mpsc, oneshot};
use tokio::time::Instant;
use tokio_modbus::client::{Context, Reader, Writer};
use tokio_modbus::{ExceptionCode, Slave};

use super::config::{RobotiqConfig, Transport};
use super::registers::{COMMAND_REGISTER, Command, REGISTER_COUNT, STATUS_REGISTER, Status};
use super::urcap::{self, MAX_LINE, Var};
use crate::{Device, Error, Result};

/// One request to the gripper.
#[derive(Debug, Clone, Copy)]
enum Op {
    Write(Command),
    Read,
}

enum Done {
    Written,
    Status(Status),
}

struct Job {
    op: Op,
    reply: oneshot::Sender<Result<Done>>,
}

/// What carries requests: the URCap socket or Modbus RTU.
#[async_trait]
trait Wire: Send {
    /// Opens the connection (also what the first request does).
    async fn open(&mut self) -> Result<()>;
    async fn write(&mut self, command: Command) -> Result<()>;
    async fn read(&mut self) -> Result<Status>;
}

/// The handle on the link's task; the task ends when this is dropped.
#[derive(Debug, Clone)]
pub(crate) struct Link {
    jobs: mpsc::Sender<Job>,
}

fn gone() -> Error {
    Error::disconnected(Device::Gripper, "the gripper's link task has ended")
}

impl Link {
    /// Connects as `config` says and starts the link's task.
    pub(crate) async fn connect(config: &RobotiqConfig) -> Result<Link> {
        let mut wire: Box<dyn Wire> = match &config.transport {
            Transport::Urcap(addr) => Box::new(UrcapWire {
                addr: *addr,
                stream: None,
                buf: Vec::new(),
                reply_timeout: config.reply_timeout,
            }),
            Transport::RtuSerial { path, baud_rate } => Box::new(RtuWire::new(
                RtuTarget::Serial {
                    path: path.clone(),
                    baud_rate: *baud_rate,
                },
                config,
            )),
            Transport::RtuTcp(addr) => Box::new(RtuWire::new(RtuTarget::Tcp(*addr), config)),
        };
        wire.open().await?;
        let (jobs, mut queue) = mpsc::channel::<Job>(8);
        tokio::spawn(async move {
            while let Some(job) = queue.recv().await {
                let done = match job.op {
                    Op::Write(c) => wire.write(c).await.map(|()| Done::Written),
                    Op::Read => wire.read().await.map(Done::Status),
                };
                // The caller may have gone (its future dropped): the
                // request ran to its end all the same.
                let _ = job.reply.send(done);
            }
        });
        Ok(Link { jobs })
    }

    async fn run(&self, op: Op) -> Result<Done> {
        let (reply, done) = oneshot::channel();
        self.jobs
            .send(Job { op, reply })
            .await
            .map_err(|_| gone())?;
        done.await.map_err(|_| gone())?
    }

    /// Writes the whole command: one `SET` line, or one FC16 write of
    /// registers 1000–1002.
    pub(crate) async fn write(&self, command: Command) -> Result<()> {
        self.run(Op::Write(command)).await.map(|_| ())
    }

    /// Reads the status.
    pub(crate) async fn read(&self) -> Result<Status> {
        match self.run(Op::Read).await? {
            Done::Status(s) => Ok(s),
            Done::Written => Err(gone()),
        }
    }
}

// ---------------------------------------------------------------------------
// The URCap socket.

struct UrcapWire {
    addr: SocketAddr,
    stream: Option<TcpStream>,
    buf: Vec<u8>,
    reply_timeout: Duration,
}

/// How long a `VAR value` without a newline waits for more bytes before it
/// counts as whole.
const BARE_REPLY_PAUSE: Duration = Duration::from_millis(20);

impl UrcapWire {
    async fn exchange(&mut self, line: &str, get: bool) -> Result<Vec<u8>> {
        let r = self.exchange_once(line, get).await;
        if r.is_err() {
            // Out of step with the socket: start afresh next time.
            self.stream = None;
        }
        r
    }

    async fn exchange_once(&mut self, line: &str, get: bool) -> Result<Vec<u8>> {
        let shown = line.trim_end();
        if self.stream.is_none() {
            self.open().await?;
        }
        let Some(stream) = self.stream.as_mut() else {
            return Err(Error::disconnected(
                Device::Gripper,
                format!("`{shown}`: not connected"),
            ));
        };
        self.buf.clear();
        let io = |e: std::io::Error, what: &str| {
            Error::disconnected(Device::Gripper, format!("`{shown}`: {what}")).with_cause(e)
        };
        let deadline = Instant::now() + self.reply_timeout;
        tokio::time::timeout_at(deadline, stream.write_all(line.as_bytes()))
            .await
            .map_err(|_| {
                Error::timeout(
                    Device::Gripper,
                    format!(
                        "`{shown}`: could not send within {:.2} s",
                        self.reply_timeout.as_secs_f64()
                    ),
                )
            })?
            .map_err(|e| io(e, "the connection failed"))?;
        let mut chunk = [0u8; 128];
        loop {
            if let Some(n) = urcap::reply_len(&self.buf) {
                return Ok(self.buf.drain(..n).collect());
            }
            if self.buf.len() > MAX_LINE {
                return Err(Error::fault(
                    Device::Gripper,
                    format!("`{shown}`: a reply longer than {MAX_LINE} bytes"),
                ));
            }
            let bare = get && !self.buf.is_empty();
            let until = if bare {
                deadline.min(Instant::now() + BARE_REPLY_PAUSE)
            } else {
                deadline
            };
            match tokio::time::timeout_at(until, stream.read(&mut chunk)).await {
                Ok(Ok(0)) => {
                    return Err(Error::disconnected(
                        Device::Gripper,
                        format!("`{shown}`: the URCap closed the connection"),
                    ));
                }
                Ok(Ok(n)) => self.buf.extend_from_slice(&chunk[..n]),
                Ok(Err(e)) => return Err(io(e, "the connection failed")),
                Err(_) if bare && Instant::now() < deadline => {
                    return Ok(std::mem::take(&mut self.buf));
                }
                Err(_) => {
                    return Err(Error::timeout(
                        Device::Gripper,
                        format!(
                            "`{shown}`: no reply from {} within {:.2} s",
                            self.addr,
                            self.reply_timeout.as_secs_f64()
                        ),
                    ));
                }
            }
        }
    }

    async fn get(&mut self, var: Var) -> Result<u8> {
        let line = urcap::get_line(var);
        let reply = self.exchange(&line, true).await?;
        urcap::parse_get_reply(&reply, var).map_err(|e| {
            let kind = if e == urcap::ReplyError::Refused {
                crate::ErrorKind::Rejected
            } else {
                crate::ErrorKind::Fault
            };
            Error::new(Device::Gripper, kind, format!("`GET {var}`: {e}"))
        })
    }
}

#[async_trait]
impl Wire for UrcapWire {
    async fn open(&mut self) -> Result<()> {
        let stream = tokio::time::timeout(self.reply_timeout, TcpStream::connect(self.addr))
            .await
            .map_err(|_| {
                Error::disconnected(
                    Device::Gripper,
                    format!(
                        "the URCap socket at {} did not accept within {:.2} s",
                        self.addr,
                        self.reply_timeout.as_secs_f64()
                    ),
                )
            })?
            .map_err(|e| {
                Error::disconnected(
                    Device::Gripper,
                    format!("cannot connect to the URCap socket at {}", self.addr),
                )
                .with_cause(e)
            })?;
        let _ = stream.set_nodelay(true);
        self.stream = Some(stream);
        Ok(())
    }

    async fn write(&mut self, c: Command) -> Result<()> {
        let line = urcap::set_line(&[
            (Var::Act, u8::from(c.act)),
            (Var::Gto, u8::from(c.gto)),
            (Var::Atr, u8::from(c.atr)),
            (Var::Pos, c.position),
            (Var::Spe, c.speed),
            (Var::For, c.force),
        ]);
        let reply = self.exchange(&line, false).await?;
        urcap::parse_set_reply(&reply).map_err(|e| {
            let kind = if e == urcap::ReplyError::Refused {
                crate::ErrorKind::Rejected
            } else {
                crate::ErrorKind::Fault
            };
            Error::new(Device::Gripper, kind, format!("`{}`: {e}", line.trim_end()))
        })
    }

    async fn read(&mut self) -> Result<Status> {
        // The echo first: once it shows a new request, what follows is of
        // the motion it started.
        let requested = self.get(Var::Pre).await?;
        let obj = self.get(Var::Obj).await?;
        let position = self.get(Var::Pos).await?;
        let sta = self.get(Var::Sta).await?;
        let flt = self.get(Var::Flt).await?;
        let gto = self.get(Var::Gto).await?;
        let range = |var: Var, v: u8, max: u8| {
            if v <= max {
                Ok(v)
            } else {
                Err(Error::fault(
                    Device::Gripper,
                    format!("`GET {var}`: {v} is not a valid {var} (0-{max})"),
                ))
            }
        };
        Ok(Status {
            act: sta != 0,
            gto: range(Var::Gto, gto, 1)? == 1,
            sta: range(Var::Sta, sta, 3)?,
            obj: range(Var::Obj, obj, 3)?,
            flt: range(Var::Flt, flt, 15)?,
            kflt: 0,
            requested,
            position,
            current: 0,
        })
    }
}

// ---------------------------------------------------------------------------
// Modbus RTU.

enum RtuTarget {
    Serial { path: PathBuf, baud_rate: u32 },
    Tcp(SocketAddr),
}

struct RtuWire {
    target: RtuTarget,
    device_id: u8,
    context: Option<Context>,
    reply_timeout: Duration,
    retries: u32,
}

/// Why an attempt failed, for the final error.
enum Failure {
    NoReply,
    Closed(std::io::Error),
    Garbled(String),
}

impl RtuWire {
    fn new(target: RtuTarget, config: &RobotiqConfig) -> Self {
        Self {
            target,
            device_id: config.device_id,
            context: None,
            reply_timeout: config.reply_timeout,
            retries: config.retries,
        }
    }

    fn place(&self) -> String {
        match &self.target {
            RtuTarget::Serial { path, .. } => path.display().to_string(),
            RtuTarget::Tcp(addr) => addr.to_string(),
        }
    }

    async fn connect(&mut self) -> Result<()> {
        let place = self.place();
        let transport: Box<dyn Transporting> = match &self.target {
            RtuTarget::Serial { path, baud_rate } => {
                let builder = tokio_serial::new(path.to_string_lossy(), *baud_rate);
                let port = tokio_serial::SerialStream::open(&builder).map_err(|e| {
                    Error::disconnected(
                        Device::Gripper,
                        format!("cannot open the serial device {place}"),
                    )
                    .with_cause(e)
                })?;
                // What an earlier, abandoned exchange left in the buffer.
                let _ = tokio_serial::SerialPort::clear(&port, tokio_serial::ClearBuffer::Input);
                Box::new(port)
            }
            RtuTarget::Tcp(addr) => {
                let stream = tokio::time::timeout(self.reply_timeout, TcpStream::connect(addr))
                    .await
                    .map_err(|_| {
                        Error::disconnected(
                            Device::Gripper,
                            format!(
                                "{place} did not accept within {:.2} s",
                                self.reply_timeout.as_secs_f64()
                            ),
                        )
                    })?
                    .map_err(|e| {
                        Error::disconnected(Device::Gripper, format!("cannot connect to {place}"))
                            .with_cause(e)
                    })?;
                let _ = stream.set_nodelay(true);
                Box::new(stream)
            }
        };
        self.context = Some(tokio_modbus::client::rtu::attach_slave(
            transport,
            Slave(self.device_id),
        ));
        Ok(())
    }

    /// Forgets the connection after a failed exchange; a serial line is
    /// left quiet for a reply time first, so a late reply is not taken
    /// for the next one's.
    async fn resync(&mut self) {
        self.context = None;
        if matches!(self.target, RtuTarget::Serial { .. }) {
            tokio::time::sleep(self.reply_timeout).await;
        }
    }

    async fn call(&mut self, what: &str, write: Option<[u16; 3]>) -> Result<Option<[u16; 3]>> {
        let mut last = Failure::NoReply;
        for _ in 0..=self.retries {
            if self.context.is_none() {
                self.connect().await?;
            }
            let Some(ctx) = self.context.as_mut() else {
                continue;
            };
            let attempt = async {
                match write {
                    Some(words) => ctx
                        .write_multiple_registers(COMMAND_REGISTER, &words)
                        .await
                        .map(|r| r.map(|()| None)),
                    None => ctx
                        .read_input_registers(STATUS_REGISTER, REGISTER_COUNT)
                        .await
                        .map(|r| r.map(Some)),
                }
            };
            match tokio::time::timeout(self.reply_timeout, attempt).await {
                Ok(Ok(Ok(None))) => return Ok(None),
                Ok(Ok(Ok(Some(words)))) => match <[u16; 3]>::try_from(words.as_slice()) {
                    Ok(regs) => return Ok(Some(regs)),
                    Err(_) => {
                        last = Failure::Garbled(format!("{} registers instead of 3", words.len()))
                    }
                },
                Ok(Ok(Err(exception))) => return Err(self.refused(what, exception)),
                Ok(Err(tokio_modbus::Error::Transport(e))) => {
                    last = match e.kind() {
                        std::io::ErrorKind::InvalidData => Failure::Garbled(e.to_string()),
                        _ => Failure::Closed(e),
                    };
                }
                Ok(Err(tokio_modbus::Error::Protocol(e))) => last = Failure::Garbled(e.to_string()),
                Err(_) => last = Failure::NoReply,
            }
            self.resync().await;
        }
        let tries = self.retries + 1;
        let head = format!("{what} (device id {} at {})", self.device_id, self.place());
        Err(match last {
            Failure::NoReply => Error::timeout(
                Device::Gripper,
                format!(
                    "{head}: no reply within {:.2} s, {tries} tries",
                    self.reply_timeout.as_secs_f64()
                ),
            ),
            Failure::Closed(e) => Error::disconnected(
                Device::Gripper,
                format!("{head}: the link failed, {tries} tries"),
            )
            .with_cause(e),
            Failure::Garbled(why) => Error::fault(
                Device::Gripper,
                format!("{head}: garbled replies, {tries} tries; the last: {why}"),
            ),
        })
    }

    fn refused(&self, what: &str, exception: ExceptionCode) -> Error {
        Error::rejected(
            Device::Gripper,
            format!(
                "{what}: device id {} refused it with the exception {exception:?}",
                self.device_id
            ),
        )
    }
}

/// A byte stream tokio-modbus can frame RTU over.
trait Transporting: tokio::io::AsyncRead + tokio::io::AsyncWrite + Unpin + Send + 'static {}
impl<T: tokio::io::AsyncRead + tokio::io::AsyncWrite + Unpin + Send + 'static> Transporting for T {}

#[async_trait]
impl Wire for RtuWire {
    async fn open(&mut self) -> Result<()> {
        self.connect().await
    }

    async fn write(&mut self, c: Command) -> Result<()> {
        self.call(
            "the FC16 write of registers 1000-1002",
            Some(c.to_registers()),
        )
        .await
        .map(|_| ())
    }

    async fn read(&mut self) -> Result<Status> {
        match self
            .call("the FC04 read of registers 2000-2002", None)
            .await?
        {
            Some(regs) => Ok(Status::from_registers(regs)),
            None => Err(Error::fault(
                Device::Gripper,
                "the FC04 read returned no registers",
            )),
        }
    }
}
