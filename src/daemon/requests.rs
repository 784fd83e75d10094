//! What each request does. Aborts go straight to the running mission's
//! abort channel; everything else that acts is journaled with its peer
//! before it takes effect, and refused when it cannot be recorded.

use std::path::PathBuf;

use serde_json::{Value, json};
use tokio::sync::{mpsc, oneshot};

use super::core::{DamagedJournal, Phase, Shared, StartRequest, lock};
use super::protocol::{ConfirmWhat, ProtocolError, Request};
use crate::supervisor::Custody;
use crate::supervisor::context::{Control, WAITING_FOR_CONFIRM};
use crate::supervisor::graph::StateId;

/// What a `pause` reply says about when it takes effect.
pub const PAUSE_NOTE: &str = "the mission holds at its next step, once the current motion ends, the arm stopped; abort stops at once";

/// Journals an operator's request durably; a request that cannot be
/// recorded is not carried out.
fn journal_first(shared: &Shared, record: &Value) -> Result<(), ProtocolError> {
    shared.journal_operator(record).map_err(|e| {
        tracing::error!("journaling an operator request: {e}");
        ProtocolError::new(
            "journal",
            format!("the request could not be recorded, so it was not carried out: {e}"),
        )
    })
}

/// Sends an abort to the running mission, never refused for want of a
/// record: the supervisor records the abort itself, and [`journal_abort`]
/// adds the peer's.
pub fn send_abort(shared: &Shared, reason: &str) -> Result<Value, ProtocolError> {
    let line = lock(&shared.abort).clone();
    if line.is_some_and(|line| line.abort(reason)) {
        Ok(json!({ "aborting": reason }))
    } else {
        Err(ProtocolError::new("not_running", "no mission is running"))
    }
}

/// Records an abort with its peer (durably; an error is logged: the abort
/// has been sent already).
pub fn journal_abort(shared: &Shared, peer: &str, reason: &str) {
    let record = json!({ "kind": "operator", "request": format!("abort: {reason}"), "peer": peer });
    if let Err(e) = shared.journal_operator(&record) {
        tracing::error!("journaling the abort from {peer}: {e}");
    }
}

/// Where an allowed ROS 2 `~/abort` (the service `service`) goes: the
/// socket's abort, with the same record, its peer the caller's DDS GID.
pub fn ros2_abort_target(
    shared: std::sync::Arc<Shared>,
    service: String,
) -> crate::ros2::AbortTarget {
    std::sync::Arc::new(move |caller: &str| {
        let reason = format!("{service} (ROS 2)");
        let answer = send_abort(&shared, &reason);
        journal_abort(&shared, &format!("ros2 {caller}"), &reason);
        answer
            .map(|_| format!("aborting: {reason}"))
            .map_err(|e| e.message)
    })
}

/// Serves one request from `peer`.
pub async fn handle(
    request: Request,
    shared: &Shared,
    starts: &mpsc::Sender<StartRequest>,
    peer: &str,
) -> Result<Value, ProtocolError> {
    let record = |request: &str| json!({ "kind": "operator", "request": request, "peer": peer });
    match request {
        Request::Status => Ok(shared.status_json()),
        Request::Watch => Ok(json!({})),
        Request::Abort { reason } => {
            let answer = send_abort(shared, &reason);
            journal_abort(shared, peer, &reason);
            answer
        }
        Request::Start { mission } => {
            let (reply, answer) = oneshot::channel();
            starts
                .send(StartRequest {
                    mission: PathBuf::from(mission),
                    peer: peer.to_owned(),
                    reply,
                })
                .await
                .map_err(|_| ProtocolError::new("shutting_down", "the daemon is shutting down"))?;
            let run = answer.await.map_err(|_| {
                ProtocolError::new("shutting_down", "the daemon is shutting down")
            })??;
            Ok(json!({ "run": run, "run_dir": shared.status_json()["run_dir"] }))
        }
        Request::Pause => {
            if !matches!(shared.phase(), Phase::Running { .. }) {
                return Err(ProtocolError::new("not_running", "no mission is running"));
            }
            // A flying MAV cannot wait on the ground's pause: it would land
            // by itself within 15 s while the mission believed it airborne;
            // nor can a launch, once its motors may spin in the hand. (The
            // supervisor holds only where `Ctx::may_pause` says it may.)
            let now = lock(&shared.status)
                .as_ref()
                .map(|s| (s.borrow().custody, s.borrow().state));
            if let Some((custody, state)) = now
                && (matches!(custody, Custody::Released | Custody::Airborne)
                    || matches!(
                        state,
                        StateId::Release | StateId::ConfirmHover | StateId::Scout
                    ))
            {
                return Err(ProtocolError::new(
                    "flying",
                    "the launch is under way or the MAV is flying: a pause is refused; abort lands it",
                ));
            }
            journal_first(shared, &record("pause"))?;
            shared.pause.send_replace(true);
            Ok(json!({ "paused": true, "note": PAUSE_NOTE }))
        }
        Request::Resume => {
            journal_first(shared, &record("resume"))?;
            shared.pause.send_replace(false);
            Ok(json!({ "paused": false }))
        }
        Request::Confirm { what, custody } => confirm(shared, peer, what, custody),
    }
}

/// A damaged journal says nothing of custody: the operator must assert it,
/// and a new run records the damage and their word.
fn leave_damaged_hold(
    shared: &Shared,
    peer: &str,
    reason: &str,
    damaged: &DamagedJournal,
    asserted: Option<Custody>,
) -> Result<Value, ProtocolError> {
    if asserted != Some(Custody::Docked) {
        return Err(ProtocolError::new(
            "custody_unknown",
            format!(
                "run {}'s journal is damaged, so nothing says where the MAV is: check the gripper and the dock, put the MAV on its dock, then `confirm --hold --custody docked`",
                damaged.run_id
            ),
        ));
    }
    let run_dir = shared
        .open_recovery_run(damaged, reason, peer)
        .map_err(|e| {
            tracing::error!("opening the recovery run: {e}");
            ProtocolError::new(
                "journal",
                format!("the release could not be recorded, so the hold stays: {e}"),
            )
        })?;
    if let Some(f) = lock(&shared.on_release_hold).as_ref() {
        f();
    }
    shared.set_phase(Phase::Idle);
    tracing::warn!(
        "{peer} released the hold on run {}'s damaged journal, asserting the MAV docked; recorded in {}",
        damaged.run_id,
        run_dir.display()
    );
    Ok(json!({
        "released_hold": reason,
        "damaged_journal": damaged.journal.with_file_name(crate::journal::DAMAGED_JOURNAL_FILE).display().to_string(),
        "recorded_in": run_dir.display().to_string(),
    }))
}

fn confirm(
    shared: &Shared,
    peer: &str,
    what: Option<ConfirmWhat>,
    asserted: Option<Custody>,
) -> Result<Value, ProtocolError> {
    if let Phase::Holding {
        reason,
        custody,
        damaged,
        ..
    } = shared.phase()
    {
        if what == Some(ConfirmWhat::Gate) {
            return Err(ProtocolError::new(
                "not_waiting",
                format!("no gate waits: the daemon holds ({reason}); `confirm --hold` releases it"),
            ));
        }
        if let Some(damaged) = damaged {
            return leave_damaged_hold(shared, peer, &reason, &damaged, asserted);
        }
        if asserted.is_some_and(|c| c != Custody::Docked) {
            return Err(ProtocolError::new(
                "not_docked",
                "a hold is released with the MAV on its dock: put it there, then `confirm --hold --custody docked`",
            ));
        }
        // The operator's decision: the carrier is safe and the MAV is
        // back on its dock. Journaled first, so a restart does not hold
        // again and a hold whose release cannot be recorded stays.
        journal_first(
            shared,
            &json!({ "kind": "hold_released", "reason": reason, "peer": peer, "custody": asserted }),
        )?;
        if let Some(f) = lock(&shared.on_release_hold).as_ref() {
            f();
        }
        shared.set_phase(Phase::Idle);
        let custody = custody.map_or("unknown".to_owned(), |c| c.to_string());
        tracing::warn!(
            "{peer} released the hold ({reason}; MAV last {custody}): missions may start"
        );
        return Ok(json!({ "released_hold": reason }));
    }
    if what == Some(ConfirmWhat::Hold) {
        return Err(ProtocolError::new(
            "not_holding",
            "the daemon holds for nothing; a gate is confirmed with `confirm`",
        ));
    }
    let waiting = lock(&shared.status)
        .as_ref()
        .and_then(|s| s.borrow().holding.clone())
        .filter(|h| h.starts_with(WAITING_FOR_CONFIRM));
    let sender = lock(&shared.control).clone();
    match (waiting, sender) {
        (Some(gate), Some(tx)) => {
            journal_first(
                shared,
                &json!({ "kind": "operator", "request": format!("confirm: {gate}"), "peer": peer }),
            )?;
            if tx.send(Control::Confirm).is_ok() {
                Ok(json!({ "confirmed": gate }))
            } else {
                Err(ProtocolError::new(
                    "nothing_to_confirm",
                    "the mission ended meanwhile",
                ))
            }
        }
        _ => Err(ProtocolError::new(
            "nothing_to_confirm",
            "nothing waits for a confirmation",
        )),
    }
}
