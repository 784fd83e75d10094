//! The URCap socket of the simulated gripper: one task per client, each
//! line answered in turn from the model.

use std::time::Duration;

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};
use tokio::task::JoinSet;

use super::model::RobotiqModel;
use crate::gripper::robotiq::registers::Command;
use crate::gripper::robotiq::urcap::{MAX_LINE, Request, Var, parse_request};

/// Serves clients until the future is dropped (which drops them too).
pub(crate) async fn serve(listener: TcpListener, model: RobotiqModel) {
    let mut clients = JoinSet::new();
    loop {
        tokio::select! {
            accepted = listener.accept() => match accepted {
                Ok((stream, peer)) => {
                    tracing::debug!(target: "mavlaunch_hal::gripper::robotiq::sim", "URCap socket: client {peer}");
                    let model = model.clone();
                    clients.spawn(async move { client(stream, model).await });
                }
                Err(e) => {
                    tracing::warn!(target: "mavlaunch_hal::gripper::robotiq::sim", "URCap socket: accept: {e}");
                    tokio::time::sleep(Duration::from_millis(50)).await;
                }
            },
            Some(_) = clients.join_next(), if !clients.is_empty() => {}
        }
    }
}

/// What the URCap answers to one line.
pub(crate) fn answer(model: &RobotiqModel, line: &str) -> String {
    match parse_request(line) {
        Ok(Request::Set(values)) => {
            let mut c: Command = model.command();
            for (var, value) in values {
                let on = value != 0;
                match var {
                    Var::Act => c.act = on,
                    Var::Gto => c.gto = on,
                    Var::Atr => c.atr = on,
                    Var::Pos => c.position = value,
                    Var::Spe => c.speed = value,
                    Var::For => c.force = value,
                    // parse_request refuses the read-only ones.
                    Var::Sta | Var::Pre | Var::Obj | Var::Flt => return "?\n".into(),
                }
            }
            model.write(c);
            "ack".into()
        }
        Ok(Request::Get(var)) => {
            let s = model.status();
            let c = model.command();
            let value = match var {
                Var::Act => u8::from(s.act),
                Var::Gto => u8::from(s.gto),
                Var::Atr => u8::from(c.atr),
                Var::Pos => s.position,
                Var::Spe => c.speed,
                Var::For => c.force,
                Var::Sta => s.sta,
                Var::Pre => s.requested,
                Var::Obj => s.obj,
                Var::Flt => s.flt,
            };
            format!("{var} {value}\n")
        }
        Err(e) => {
            tracing::info!(target: "mavlaunch_hal::gripper::robotiq::sim", "URCap socket: {line:?} refused: {}", crate::text::Escaped(&e.to_string()));
            "?\n".into()
        }
    }
}

async fn client(mut stream: TcpStream, model: RobotiqModel) {
    let generation = model.generation();
    let mut buf: Vec<u8> = Vec::with_capacity(MAX_LINE);
    let mut chunk = [0u8; 256];
    loop {
        let n = tokio::select! {
            r = stream.read(&mut chunk) => match r {
                Ok(0) | Err(_) => return,
                Ok(n) => n,
            },
            () = tokio::time::sleep(Duration::from_millis(20)) => 0,
        };
        if model.generation() != generation || model.link_down() {
            return;
        }
        buf.extend_from_slice(&chunk[..n]);
        while let Some(i) = buf.iter().position(|&b| b == b'\n') {
            let line: Vec<u8> = buf.drain(..=i).collect();
            let text = String::from_utf8_lossy(&line);
            let text = text.trim();
            if !model.answers() {
                continue;
            }
            let reply = answer(&model, text);
            tracing::trace!(target: "mavlaunch_hal::gripper::robotiq::sim", "URCap socket: {text:?} -> {reply:?}");
            let delay = model.reply_delay();
            if !delay.is_zero() {
                tokio::time::sleep(delay).await;
            }
            if stream.write_all(reply.as_bytes()).await.is_err() {
                return;
            }
        }
        if buf.len() > MAX_LINE {
            // A line too long for the URCap: refused, and skipped.
            buf.clear();
            if model.answers() && stream.write_all(b"?\n").await.is_err() {
                return;
            }
        }
    }
}
