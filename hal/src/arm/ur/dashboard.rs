//! The dashboard server's client (port 29999): one command line, one
//! reply line, each reply read within the timeout and checked.

use std::net::SocketAddr;
use std::time::Duration;

use tokio::io::{AsyncBufReadExt, AsyncReadExt, AsyncWriteExt, BufReader};
use tokio::net::TcpStream;

use crate::{Device, Error, Result};

/// The longest reply line read.
const MAX_REPLY: u64 = 4096;

/// A connected dashboard.
#[derive(Debug)]
pub struct Dashboard {
    stream: BufReader<TcpStream>,
    addr: SocketAddr,
    timeout: Duration,
}

impl Dashboard {
    /// Connects and reads the greeting.
    pub async fn connect(addr: SocketAddr, timeout: Duration) -> Result<Self> {
        let stream = tokio::time::timeout(timeout, TcpStream::connect(addr))
            .await
            .map_err(|_| {
                Error::timeout(
                    Device::Arm,
                    format!("dashboard {addr}: no connection within {timeout:?}"),
                )
            })?
            .map_err(|e| {
                Error::disconnected(Device::Arm, format!("dashboard {addr}: connect")).with_cause(e)
            })?;
        let mut dashboard = Self {
            stream: BufReader::new(stream),
            addr,
            timeout,
        };
        let greeting = dashboard.read_line("the greeting").await?;
        if !greeting.contains("Dashboard Server") {
            return Err(Error::rejected(
                Device::Arm,
                format!(
                    "dashboard {addr}: not a UR dashboard server: greeting `{}`",
                    crate::text::Escaped(&greeting)
                ),
            ));
        }
        Ok(dashboard)
    }

    async fn read_line(&mut self, what: &str) -> Result<String> {
        let mut line = Vec::new();
        let mut limited = (&mut self.stream).take(MAX_REPLY);
        let read = tokio::time::timeout(self.timeout, limited.read_until(b'\n', &mut line)).await;
        let addr = self.addr;
        match read {
            Err(_) => Err(Error::timeout(
                Device::Arm,
                format!(
                    "dashboard {addr}: no reply to {what} within {:.1} s",
                    self.timeout.as_secs_f64()
                ),
            )),
            Ok(Err(e)) => Err(Error::disconnected(
                Device::Arm,
                format!("dashboard {addr}: reading {what}"),
            )
            .with_cause(e)),
            Ok(Ok(0)) => Err(Error::disconnected(
                Device::Arm,
                format!("dashboard {addr}: the connection closed before {what}"),
            )),
            Ok(Ok(_)) => Ok(String::from_utf8_lossy(&line).trim().to_owned()),
        }
    }

    /// Sends `command` and returns its reply line.
    pub async fn command(&mut self, command: &str) -> Result<String> {
        tracing::debug!(target: "ur", "dashboard: {command}");
        let addr = self.addr;
        let line = format!("{command}\n");
        tokio::time::timeout(
            self.timeout,
            self.stream.get_mut().write_all(line.as_bytes()),
        )
        .await
        .map_err(|_| {
            Error::timeout(
                Device::Arm,
                format!("dashboard {addr}: sending `{command}`"),
            )
        })?
        .map_err(|e| {
            Error::disconnected(
                Device::Arm,
                format!("dashboard {addr}: sending `{command}`"),
            )
            .with_cause(e)
        })?;
        self.read_line(&format!("`{command}`")).await
    }

    /// Sends `command` and checks that its reply contains `expected`.
    pub async fn expect(&mut self, command: &str, expected: &str) -> Result<String> {
        let reply = self.command(command).await?;
        if reply.contains(expected) {
            Ok(reply)
        } else {
            Err(Error::rejected(
                Device::Arm,
                format!(
                    "dashboard: `{command}` answered `{}`",
                    crate::text::Escaped(&reply)
                ),
            ))
        }
    }

    /// `PolyscopeVersion`: the software version's four numbers.
    pub async fn polyscope_version(&mut self) -> Result<[u32; 4]> {
        let reply = self.command("PolyscopeVersion").await?;
        parse_version(&reply).ok_or_else(|| {
            Error::rejected(
                Device::Arm,
                format!(
                    "dashboard: `PolyscopeVersion` answered `{}`, no version in it",
                    crate::text::Escaped(&reply)
                ),
            )
        })
    }

    /// `robotmode`: the mode's name (`RUNNING`, `POWER_OFF`, …).
    pub async fn robot_mode(&mut self) -> Result<String> {
        let reply = self.command("robotmode").await?;
        reply
            .strip_prefix("Robotmode: ")
            .map(str::to_owned)
            .ok_or_else(|| {
                Error::rejected(
                    Device::Arm,
                    format!(
                        "dashboard: `robotmode` answered `{}`",
                        crate::text::Escaped(&reply)
                    ),
                )
            })
    }

    /// `safetystatus`: `NORMAL`, `PROTECTIVE_STOP`, …
    pub async fn safety_status(&mut self) -> Result<String> {
        let reply = self.command("safetystatus").await?;
        reply
            .strip_prefix("Safetystatus: ")
            .map(str::to_owned)
            .ok_or_else(|| {
                Error::rejected(
                    Device::Arm,
                    format!(
                        "dashboard: `safetystatus` answered `{}`",
                        crate::text::Escaped(&reply)
                    ),
                )
            })
    }

    /// `is in remote control`.
    pub async fn in_remote_control(&mut self) -> Result<bool> {
        let reply = self.command("is in remote control").await?;
        match reply.trim() {
            "true" => Ok(true),
            "false" => Ok(false),
            _ => Err(Error::rejected(
                Device::Arm,
                format!(
                    "dashboard: `is in remote control` answered `{}`",
                    crate::text::Escaped(&reply)
                ),
            )),
        }
    }
}

/// The first `a.b.c.d` in `text`.
pub fn parse_version(text: &str) -> Option<[u32; 4]> {
    text.split(|c: char| !(c.is_ascii_digit() || c == '.'))
        .find_map(|word| {
            let parts: Vec<&str> = word.split('.').collect();
            if parts.len() < 4 {
                return None;
            }
            let mut v = [0u32; 4];
            for (slot, p) in v.iter_mut().zip(&parts) {
                *slot = p.parse().ok()?;
            }
            Some(v)
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn versions_are_read_from_the_reply() {
        assert_eq!(
            parse_version("URSoftware 5.11.6.108949 (Mar 10 2023)"),
            Some([5, 11, 6, 108_949])
        );
        assert_eq!(parse_version("URSoftware 5.11 (x)"), None);
        assert_eq!(parse_version(""), None);
    }
}
