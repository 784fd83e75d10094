//! Modbus RTU for the simulated gripper, framed by tokio-modbus: the
//! service (function codes 04, 16 and 23 on the gripper's registers, one
//! device id, silence for the others), the wire that corrupts frames, and
//! the serial port relayed to the RTU-over-TCP server.

use std::future::Future;
use std::io;
use std::net::SocketAddr;
use std::pin::Pin;
use std::task::{Context, Poll};
use std::time::Duration;

use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};
use tokio::net::{TcpListener, TcpStream};
use tokio_modbus::server::Service;
use tokio_modbus::{ExceptionCode, Request, Response, SlaveRequest};

use super::model::RobotiqModel;
use crate::gripper::robotiq::registers::{COMMAND_REGISTER, Command, STATUS_REGISTER};

/// Registers past the three the 2F uses that still answer (reserved,
/// zero): the gripper maps 8 of each.
const MAPPED: u16 = 8;

/// The gripper's Modbus service.
#[derive(Debug, Clone)]
pub(crate) struct Gripper {
    pub model: RobotiqModel,
    pub device_id: u8,
}

type Reply = Result<Option<Response>, ExceptionCode>;

impl Gripper {
    fn in_block(first: u16, addr: u16, count: usize) -> bool {
        let end = usize::from(addr) + count;
        addr >= first && end <= usize::from(first + MAPPED) && count > 0
    }

    fn read_status(&self, addr: u16, count: u16) -> Result<Vec<u16>, ExceptionCode> {
        if !Self::in_block(STATUS_REGISTER, addr, usize::from(count)) {
            return Err(ExceptionCode::IllegalDataAddress);
        }
        let regs = self.model.status().to_registers();
        let first = usize::from(addr - STATUS_REGISTER);
        Ok((first..first + usize::from(count))
            .map(|i| regs.get(i).copied().unwrap_or(0))
            .collect())
    }

    fn write_command(&self, addr: u16, words: &[u16]) -> Result<(), ExceptionCode> {
        if !Self::in_block(COMMAND_REGISTER, addr, words.len()) {
            return Err(ExceptionCode::IllegalDataAddress);
        }
        let mut regs = self.model.command().to_registers();
        let first = usize::from(addr - COMMAND_REGISTER);
        for (i, w) in words.iter().enumerate() {
            if let Some(r) = regs.get_mut(first + i) {
                *r = *w;
            }
        }
        self.model.write(Command::from_registers(regs));
        Ok(())
    }

    /// The answer to one request (`None`: silence).
    pub(crate) fn answer(&self, req: &SlaveRequest<'_>) -> Reply {
        if req.slave != self.device_id || !self.model.answers() {
            return Ok(None);
        }
        match &req.request {
            Request::ReadInputRegisters(addr, count) => self
                .read_status(*addr, *count)
                .map(|r| Some(Response::ReadInputRegisters(r))),
            Request::WriteMultipleRegisters(addr, words) => {
                self.write_command(*addr, words)?;
                Ok(Some(Response::WriteMultipleRegisters(
                    *addr,
                    words.len() as u16,
                )))
            }
            Request::ReadWriteMultipleRegisters(read_addr, count, write_addr, words) => {
                // The write comes first, then the read (the standard's order).
                if !Self::in_block(STATUS_REGISTER, *read_addr, usize::from(*count)) {
                    return Err(ExceptionCode::IllegalDataAddress);
                }
                self.write_command(*write_addr, words)?;
                self.read_status(*read_addr, *count)
                    .map(|r| Some(Response::ReadWriteMultipleRegisters(r)))
            }
            _ => Err(ExceptionCode::IllegalFunction),
        }
    }
}

impl Service for Gripper {
    type Request = SlaveRequest<'static>;
    type Response = Option<Response>;
    type Exception = ExceptionCode;
    type Future = Pin<Box<dyn Future<Output = Reply> + Send>>;

    fn call(&self, req: Self::Request) -> Self::Future {
        let reply = self.answer(&req);
        tracing::trace!(target: "mavlaunch_hal::gripper::robotiq::sim", "Modbus: {req:?} -> {reply:?}");
        let delay = self.model.reply_delay();
        Box::pin(async move {
            if !delay.is_zero() {
                tokio::time::sleep(delay).await;
            }
            reply
        })
    }
}

/// A byte stream whose frames the model may corrupt (one bit of one byte
/// per corrupted read or write), as a noisy RS-485 line does.
#[derive(Debug)]
pub(crate) struct NoisyWire<T> {
    inner: T,
    model: RobotiqModel,
}

impl<T: AsyncRead + Unpin> AsyncRead for NoisyWire<T> {
    fn poll_read(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<io::Result<()>> {
        let before = buf.filled().len();
        let r = Pin::new(&mut self.inner).poll_read(cx, buf);
        let got = buf.filled().len() - before;
        if let Some((byte, bit)) = self.model.corruption(got) {
            buf.filled_mut()[before + byte] ^= 1 << bit;
        }
        r
    }
}

impl<T: AsyncWrite + Unpin> AsyncWrite for NoisyWire<T> {
    fn poll_write(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        data: &[u8],
    ) -> Poll<io::Result<usize>> {
        match self.model.corruption(data.len()) {
            None => Pin::new(&mut self.inner).poll_write(cx, data),
            Some((byte, bit)) => {
                let mut noisy = data.to_vec();
                noisy[byte] ^= 1 << bit;
                Pin::new(&mut self.inner).poll_write(cx, &noisy)
            }
        }
    }

    fn poll_flush(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.inner).poll_flush(cx)
    }

    fn poll_shutdown(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.inner).poll_shutdown(cx)
    }
}

/// Serves RTU over TCP on `listener` until the future is dropped (which
/// cancels its connections too).
pub(crate) async fn serve_rtu_over_tcp(
    listener: TcpListener,
    model: RobotiqModel,
    device_id: u8,
) -> io::Result<()> {
    let server = tokio_modbus::server::rtu_over_tcp::Server::new(listener);
    let on_connected = |stream: TcpStream, peer: SocketAddr| {
        let model = model.clone();
        async move {
            tracing::debug!(target: "mavlaunch_hal::gripper::robotiq::sim", "Modbus RTU over TCP: client {peer}");
            if model.link_down() {
                return Ok(None);
            }
            let wire = NoisyWire {
                inner: Watched {
                    inner: stream,
                    generation: model.generation(),
                    model: model.clone(),
                    tick: Box::pin(tokio::time::sleep(Duration::from_millis(50))),
                },
                model: model.clone(),
            };
            Ok(Some((Gripper { model, device_id }, wire)))
        }
    };
    let on_error = |e: io::Error| {
        tracing::debug!(target: "mavlaunch_hal::gripper::robotiq::sim", "Modbus RTU over TCP: connection ended: {e}");
    };
    server.serve(&on_connected, on_error).await
}

/// A connection that ends when the model drops its connections.
#[derive(Debug)]
pub(crate) struct Watched<T> {
    inner: T,
    generation: u64,
    model: RobotiqModel,
    tick: Pin<Box<tokio::time::Sleep>>,
}

impl<T> Watched<T> {
    fn dropped(&self) -> bool {
        self.model.generation() != self.generation || self.model.link_down()
    }
}

fn gone() -> io::Error {
    io::Error::new(io::ErrorKind::ConnectionAborted, "dropped by the simulator")
}

impl<T: AsyncRead + Unpin> AsyncRead for Watched<T> {
    fn poll_read(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<io::Result<()>> {
        if self.dropped() {
            return Poll::Ready(Err(gone()));
        }
        // Wake now and then to notice a drop while nothing arrives.
        while self.tick.as_mut().poll(cx).is_ready() {
            let next = tokio::time::Instant::now() + Duration::from_millis(50);
            self.tick.as_mut().reset(next);
        }
        Pin::new(&mut self.inner).poll_read(cx, buf)
    }
}

impl<T: AsyncWrite + Unpin> AsyncWrite for Watched<T> {
    fn poll_write(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        data: &[u8],
    ) -> Poll<io::Result<usize>> {
        if self.dropped() {
            return Poll::Ready(Err(gone()));
        }
        Pin::new(&mut self.inner).poll_write(cx, data)
    }

    fn poll_flush(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.inner).poll_flush(cx)
    }

    fn poll_shutdown(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.inner).poll_shutdown(cx)
    }
}

/// How long the serial relay lets a request go unanswered before it
/// starts the framing afresh.
const RESYNC_SILENCE: Duration = Duration::from_millis(50);

/// Serves Modbus RTU on the serial device at `path`: the port is relayed
/// byte for byte to an RTU-over-TCP server on loopback, so both carry the
/// same framing, service and wire faults. Ends when dropped.
pub(crate) async fn serve_serial(
    serial: tokio_serial::SerialStream,
    model: RobotiqModel,
    device_id: u8,
) -> io::Result<()> {
    let listener = TcpListener::bind(SocketAddr::from(([127, 0, 0, 1], 0))).await?;
    let addr = listener.local_addr()?;
    let server = serve_rtu_over_tcp(listener, model.clone(), device_id);
    let relay = async move {
        use tokio::io::{AsyncReadExt, AsyncWriteExt};
        let mut serial = serial;
        let (mut from_serial, mut from_tcp) = ([0u8; 512], [0u8; 512]);
        loop {
            let mut tcp = TcpStream::connect(addr).await?;
            let _ = tcp.set_nodelay(true);
            // Until the server ends the connection (undecodable frames, or
            // the model dropped it), or a request goes unanswered (a real
            // device finds the next frame after a silence; the server's
            // framing would wait on a corrupted length): then relay
            // through a new one.
            let mut unanswered: Option<tokio::time::Instant> = None;
            loop {
                let resync =
                    unanswered.map(|since| since + RESYNC_SILENCE + model.wire_faults().slow_reply);
                tokio::select! {
                    () = async {
                        match resync {
                            Some(at) => tokio::time::sleep_until(at).await,
                            None => std::future::pending().await,
                        }
                    } => break,
                    r = serial.read(&mut from_serial) => match r {
                        Ok(n) if n > 0 => {
                            unanswered.get_or_insert_with(tokio::time::Instant::now);
                            if tcp.write_all(&from_serial[..n]).await.is_err() {
                                break;
                            }
                        }
                        // The port's other end closed: wait for it.
                        _ => tokio::time::sleep(Duration::from_millis(20)).await,
                    },
                    r = tcp.read(&mut from_tcp) => match r {
                        Ok(n) if n > 0 => {
                            unanswered = None;
                            serial.write_all(&from_tcp[..n]).await?;
                        }
                        _ => break,
                    },
                }
            }
            tracing::debug!(target: "mavlaunch_hal::gripper::robotiq::sim", "serial relay: the server ended a connection");
        }
    };
    tokio::select! {
        r = server => r,
        r = relay => r,
    }
}
