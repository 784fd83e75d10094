//! Connecting to the controller: the addresses, the dashboard's checks
//! (remote control, power on, brake release), the RTDE handshake and our
//! program started, with reconnection and back-off.

use std::net::SocketAddr;
use std::time::Duration;

use tokio::io::AsyncWriteExt;
use tokio::net::TcpStream;
use tokio::time::Instant;

use crate::device::SafetyStatus;
use crate::{Device, Error, ErrorKind, Result};

use super::super::dashboard::Dashboard;
use super::super::link::{ControllerState, RtdeLink};
use super::super::script::{self, command, state};
use super::super::sim::runtime;
use super::{Connection, UrArm, safety_of};

impl UrArm {
    async fn resolve(&self, port: u16) -> Result<SocketAddr> {
        let host = self.config.host.as_str();
        let lookup = tokio::time::timeout(
            self.config.connect_timeout,
            tokio::net::lookup_host((host, port)),
        )
        .await
        .map_err(|_| {
            Error::timeout(
                Device::Arm,
                format!("UR controller `{host}`: name lookup timed out"),
            )
        })?
        .map_err(|e| {
            Error::rejected(
                Device::Arm,
                format!("UR controller `{host}`: not a host: {e}"),
            )
            .with_cause(e)
        })?;
        let mut addrs: Vec<SocketAddr> = lookup.collect();
        addrs.sort_by_key(|a| !a.is_ipv4());
        addrs.first().copied().ok_or_else(|| {
            Error::rejected(Device::Arm, format!("UR controller `{host}`: no address"))
        })
    }

    /// The link, reconnected (with back-off, the whole setup) if it is
    /// down or was never made.
    pub(super) async fn ensure(&mut self) -> Result<&mut Connection> {
        if self.link.as_ref().is_some_and(|c| c.rtde.is_down()) {
            self.link = None;
        }
        if self.link.is_none() {
            let mut backoff = self.config.reconnect_backoff;
            let mut attempt = 0;
            let connection = loop {
                attempt += 1;
                match self.setup().await {
                    Ok(c) => break c,
                    Err(e)
                        if attempt < self.config.reconnect_attempts
                            && matches!(e.kind(), ErrorKind::Disconnected | ErrorKind::Timeout) =>
                    {
                        tracing::warn!(target: "ur", "connecting (attempt {attempt}): {e:#}; again in {backoff:?}");
                        tokio::time::sleep(backoff).await;
                        backoff = (backoff * 2).min(self.config.reconnect_max_backoff);
                    }
                    Err(e) => return Err(e),
                }
            };
            self.stop_line
                .set_link(Some(connection.rtde.input_sender()));
            self.link = Some(connection);
        }
        self.link
            .as_mut()
            .ok_or_else(|| Error::disconnected(Device::Arm, "no link"))
    }

    /// The whole setup, from nothing.
    async fn setup(&mut self) -> Result<Connection> {
        let timeout = self.config.connect_timeout;
        let dashboard_addr = self.resolve(self.config.dashboard_port).await?;
        let rtde_addr = self.resolve(self.config.rtde_port).await?;
        let script_addr = self.resolve(self.config.script_port).await?;
        let mut dashboard =
            Dashboard::connect(dashboard_addr, self.config.dashboard_timeout).await?;
        let version = dashboard.polyscope_version().await?;
        tracing::info!(target: "ur", "UR controller at {dashboard_addr}: PolyScope {}.{}.{}.{}", version[0], version[1], version[2], version[3]);
        if !dashboard.in_remote_control().await? {
            return Err(Error::rejected(
                Device::Arm,
                format!(
                    "the UR controller at {} is in local mode: switch it to remote control on \
                     the teach pendant (programs sent to it would be ignored)",
                    self.config.host
                ),
            ));
        }
        self.power_up(&mut dashboard).await?;
        let rtde = RtdeLink::connect(rtde_addr, self.params.reg_offset, timeout).await?;
        let mut connection = Connection {
            dashboard,
            rtde,
            script_addr,
        };
        let s = self.first_state(&mut connection).await?;
        self.sequence = s.program_sequence;
        if safety_of(&s) == SafetyStatus::Normal {
            self.start_program(&mut connection).await?;
        } else {
            tracing::warn!(target: "ur", "connected in {:?}: the program starts once it is cleared", safety_of(&s));
        }
        Ok(connection)
    }

    async fn power_up(&self, dashboard: &mut Dashboard) -> Result<()> {
        let deadline = Instant::now() + self.config.connect_timeout;
        loop {
            let mode = dashboard.robot_mode().await?;
            match mode.as_str() {
                "RUNNING" => return Ok(()),
                "POWER_OFF" => {
                    dashboard.expect("power on", "Powering on").await?;
                }
                "IDLE" => {
                    dashboard.expect("brake release", "Brake releasing").await?;
                }
                _ => {}
            }
            if Instant::now() >= deadline {
                return Err(Error::timeout(
                    Device::Arm,
                    format!("the UR controller stays in robot mode {mode}, not RUNNING"),
                ));
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    }

    async fn first_state(&self, c: &mut Connection) -> Result<std::sync::Arc<ControllerState>> {
        if let Ok(s) = c.rtde.latest() {
            return Ok(s);
        }
        let mut rx = c.rtde.state.clone();
        RtdeLink::next_state(&mut rx, c.rtde.addr, self.config.connect_timeout).await
    }

    /// Sends our program and waits for it to report ready.
    pub(super) async fn start_program(&mut self, c: &mut Connection) -> Result<()> {
        // The program takes the current sequence number as already seen.
        c.rtde.send_input(command::IDLE, self.sequence, [0.0; 6])?;
        let text = script::program(&self.params);
        let addr = c.script_addr;
        let timeout = self.config.connect_timeout;
        let sent = tokio::time::timeout(timeout, async {
            let mut stream = TcpStream::connect(addr).await?;
            stream.write_all(text.as_bytes()).await?;
            stream.shutdown().await
        })
        .await;
        match sent {
            Err(_) => {
                return Err(Error::timeout(
                    Device::Arm,
                    format!("script port {addr}: the program not sent within {timeout:?}"),
                ));
            }
            Ok(Err(e)) => {
                return Err(Error::disconnected(
                    Device::Arm,
                    format!("script port {addr}: sending the program"),
                )
                .with_cause(e));
            }
            Ok(Ok(())) => {}
        }
        tracing::debug!(target: "ur", "program sent to {addr}");
        let mut rx = c.rtde.state.clone();
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            let s = match RtdeLink::next_state(&mut rx, c.rtde.addr, left).await {
                Ok(s) => s,
                Err(e) if e.kind() == ErrorKind::Timeout => {
                    return Err(Error::rejected(
                        Device::Arm,
                        format!(
                            "the UR controller did not start the control program within {timeout:?} \
                             (its messages are in the log: local mode, a safety stop, or the program refused)"
                        ),
                    ));
                }
                Err(e) => return Err(e),
            };
            if s.runtime_state == runtime::PLAYING
                && s.program_state == state::READY
                && s.program_sequence == self.sequence
            {
                return Ok(());
            }
        }
    }
}
