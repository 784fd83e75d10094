//! A simulated Robotiq 2F that speaks both of the real one's protocols:
//! the URCap socket, Modbus RTU on a serial device, and RTU framing over
//! TCP, all from one [`RobotiqModel`] over the simulated gripper.

mod modbus_server;
mod model;
mod urcap_server;

use std::io;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

use tokio::net::TcpListener;

pub use model::{ACTIVATION_TIME, RobotiqModel, WireFaults};

/// The Modbus service's answer to one request, for tests of bad input.
#[cfg(test)]
pub(crate) fn modbus_server_for_tests(
    model: RobotiqModel,
) -> impl Fn(
    tokio_modbus::SlaveRequest<'_>,
) -> Result<Option<tokio_modbus::Response>, tokio_modbus::ExceptionCode> {
    let service = modbus_server::Gripper {
        model,
        device_id: 9,
    };
    move |req| service.answer(&req)
}

/// Where the simulator serves.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotiqSimConfig {
    /// The URCap socket (a real controller: port 63352).
    pub socket: Option<SocketAddr>,
    /// Modbus RTU framing over TCP (the RS-485 URCap: port 54321).
    pub rtu_tcp: Option<SocketAddr>,
    /// Modbus RTU on this serial device (one end of a pseudo-terminal
    /// pair, in tests), at `baud_rate` 8N1.
    pub serial: Option<PathBuf>,
    pub baud_rate: u32,
    /// The Modbus device id it answers (a 2F: 9).
    pub device_id: u8,
}

impl Default for RobotiqSimConfig {
    fn default() -> Self {
        Self {
            socket: None,
            rtu_tcp: None,
            serial: None,
            baud_rate: 115_200,
            device_id: 9,
        }
    }
}

/// How often the model moves time on without a request.
const TICK: Duration = Duration::from_millis(5);

/// The bound simulator, before it runs.
#[derive(Debug)]
pub struct RobotiqSim {
    model: RobotiqModel,
    socket: Option<TcpListener>,
    rtu_tcp: Option<TcpListener>,
    serial: Option<tokio_serial::SerialStream>,
    device_id: u8,
}

impl RobotiqSim {
    /// Binds what `config` asks for (nothing is served until
    /// [`RobotiqSim::run`] or [`RobotiqSim::spawn`]).
    ///
    /// # Errors
    /// An address cannot be bound or the serial device cannot be opened.
    pub async fn bind(model: RobotiqModel, config: &RobotiqSimConfig) -> io::Result<Self> {
        let socket = match config.socket {
            Some(addr) => Some(TcpListener::bind(addr).await?),
            None => None,
        };
        let rtu_tcp = match config.rtu_tcp {
            Some(addr) => Some(TcpListener::bind(addr).await?),
            None => None,
        };
        let serial = match &config.serial {
            Some(path) => {
                let builder = tokio_serial::new(path.to_string_lossy(), config.baud_rate);
                Some(tokio_serial::SerialStream::open(&builder).map_err(|e| {
                    io::Error::new(io::ErrorKind::NotFound, format!("{}: {e}", path.display()))
                })?)
            }
            None => None,
        };
        Ok(Self {
            model,
            socket,
            rtu_tcp,
            serial,
            device_id: config.device_id,
        })
    }

    pub fn model(&self) -> &RobotiqModel {
        &self.model
    }

    /// The URCap socket's address, if served.
    pub fn socket_addr(&self) -> Option<SocketAddr> {
        self.socket.as_ref().and_then(|l| l.local_addr().ok())
    }

    /// The RTU-over-TCP address, if served.
    pub fn rtu_tcp_addr(&self) -> Option<SocketAddr> {
        self.rtu_tcp.as_ref().and_then(|l| l.local_addr().ok())
    }

    /// Serves until dropped, or until a server fails.
    ///
    /// # Errors
    /// A server's listener or the serial device fails.
    pub async fn run(self) -> io::Result<()> {
        let Self {
            model,
            socket,
            rtu_tcp,
            serial,
            device_id,
        } = self;
        let ticker = {
            let model = model.clone();
            async move {
                let mut every = tokio::time::interval(TICK);
                every.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
                loop {
                    every.tick().await;
                    model.tick();
                }
            }
        };
        let urcap = async {
            match socket {
                Some(l) => urcap_server::serve(l, model.clone()).await,
                None => std::future::pending().await,
            }
        };
        let rtu = async {
            match rtu_tcp {
                Some(l) => modbus_server::serve_rtu_over_tcp(l, model.clone(), device_id).await,
                None => std::future::pending().await,
            }
        };
        let serial = async {
            match serial {
                Some(s) => modbus_server::serve_serial(s, model.clone(), device_id).await,
                None => std::future::pending().await,
            }
        };
        tokio::select! {
            () = ticker => Ok(()),
            () = urcap => Ok(()),
            r = rtu => r,
            r = serial => r,
        }
    }

    /// Runs it in a task; aborting (or dropping the handle's task) stops
    /// every server and connection.
    pub fn spawn(self) -> RobotiqSimHandle {
        let socket = self.socket_addr();
        let rtu_tcp = self.rtu_tcp_addr();
        let model = self.model.clone();
        let task = tokio::spawn(async move {
            if let Err(e) = self.run().await {
                tracing::warn!(target: "mavlaunch_hal::gripper::robotiq::sim", "the Robotiq simulator stopped: {e}");
            }
        });
        RobotiqSimHandle {
            model,
            socket,
            rtu_tcp,
            task: Some(task),
        }
    }
}

/// A running simulator; dropping it stops it.
#[derive(Debug)]
pub struct RobotiqSimHandle {
    pub model: RobotiqModel,
    pub socket: Option<SocketAddr>,
    pub rtu_tcp: Option<SocketAddr>,
    task: Option<tokio::task::JoinHandle<()>>,
}

impl Drop for RobotiqSimHandle {
    fn drop(&mut self) {
        if let Some(task) = self.task.take() {
            task.abort();
        }
    }
}

impl RobotiqSimHandle {
    /// Hands the task over (to a caller that stops it by aborting it).
    pub fn into_task(mut self) -> Option<tokio::task::JoinHandle<()>> {
        self.task.take()
    }
}
