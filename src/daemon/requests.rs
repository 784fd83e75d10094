//! What each request does. Aborts go straight to the running mission's
//! abort channel; everything else that acts is journaled with its peer
//! before it takes effect, and refused when it cannot be recorded.

use std::path::PathBuf;

use tokio::sync::{mpsc, oneshot};

use super::core::{LoopRequest, Phase, ReleaseRequest, Shared, StartRequest};
use super::protocol::{ConfirmWhat, ProtocolError, Request};
use super::record::JournalRecord;
use super::reply::Answer;
use crate::supervisor::context::{Control, WAITING_FOR_CONFIRM, pause_allowed};

/// What a `pause` reply says about when it takes effect.
pub const PAUSE_NOTE: &str = "the mission holds at its next step, once the current motion ends, the arm stopped; abort stops at once";

/// Journals an operator's request durably; a request that cannot be
/// recorded is not carried out.
async fn journal_first(shared: &Shared, record: &JournalRecord) -> Result<(), ProtocolError> {
    shared.journal_operator(record).await.map_err(|e| {
        tracing::error!("journaling an operator request: {e}");
        ProtocolError::new(
            "journal",
            format!("the request could not be recorded, so it was not carried out: {e}"),
        )
    })
}

/// The log line of aborts with nothing to abort: a burst is one line a
/// second, with its count.
static NOTHING_TO_ABORT: crate::resources::RateLimited =
    crate::resources::RateLimited::new(std::time::Duration::from_secs(1));

/// Sends an abort to the running mission, never refused for want of a
/// record: the supervisor records the abort itself, and [`journal_abort`]
/// adds the peer's. With nothing to abort the answer says so, and the
/// daemon's log (not a finished run's journal) has it.
pub fn send_abort(shared: &Shared, reason: &str, peer: &str) -> Result<Answer, ProtocolError> {
    let line = shared.abort_line();
    if line.is_some_and(|line| line.abort(reason)) {
        return Ok(Answer::Aborting {
            aborting: reason.to_owned(),
        });
    }
    let what = match shared.phase() {
        Phase::Idle => "the daemon is idle".to_owned(),
        Phase::Holding { reason, .. } => format!("the daemon holds ({reason})"),
        Phase::Running { mission, .. } => format!("mission {mission:?} is ending"),
    };
    if let Some(suppressed) = NOTHING_TO_ABORT.check() {
        tracing::warn!(
            "abort from {peer} ({}): nothing to abort, {what}{}",
            mavlaunch_hal::text::Escaped(reason),
            crate::resources::suppressed_note(suppressed, std::time::Duration::from_secs(1))
        );
    }
    Err(ProtocolError::new(
        "nothing_to_abort",
        format!("nothing to abort: no mission is running ({what})"),
    ))
}

/// The record of an abort that was sent, with its peer.
fn abort_record(peer: &str, reason: &str) -> JournalRecord {
    JournalRecord::operator(format!("abort: {reason}"), peer)
}

/// Records an abort that was sent, with its peer (durably; an error is
/// logged: the abort has acted already).
pub async fn journal_abort(shared: &Shared, peer: &str, reason: &str) {
    if let Err(e) = shared.journal_operator(&abort_record(peer, reason)).await {
        tracing::error!("journaling the abort from {peer}: {e}");
    }
}

/// [`journal_abort`] from a thread that is not a task (the ROS 2 bridge's).
pub fn journal_abort_blocking(shared: &Shared, peer: &str, reason: &str) {
    if let Err(e) = shared.journal.append_blocking(
        abort_record(peer, reason).to_value(),
        crate::journal::Durability::Sync,
    ) {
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
        let peer = format!("ros2 {caller}");
        let answer = send_abort(&shared, &reason, &peer);
        if answer.is_ok() {
            journal_abort_blocking(&shared, &peer, &reason);
        }
        answer
            .map(|_| format!("aborting: {reason}"))
            .map_err(|e| crate::ros2::NothingToAbort { why: e.message })
    })
}

/// Serves one request from `peer`.
pub async fn handle(
    request: Request,
    shared: &Shared,
    main_loop: &mpsc::Sender<LoopRequest>,
    peer: &str,
) -> Result<Answer, ProtocolError> {
    let record = |request: &str| JournalRecord::operator(request, peer);
    let gone = || ProtocolError::new("shutting_down", "the daemon is shutting down");
    match request {
        Request::Status => Ok(Answer::Status(shared.status())),
        // The socket streams the events after this answer.
        Request::Watch => Ok(Answer::Watching { watching: true }),
        Request::Abort { reason } => {
            let answer = send_abort(shared, &reason, peer);
            if answer.is_ok() {
                journal_abort(shared, peer, &reason).await;
            }
            answer
        }
        Request::Start { mission } => {
            let (reply, answer) = oneshot::channel();
            main_loop
                .send(LoopRequest::Start(StartRequest {
                    mission: PathBuf::from(mission),
                    peer: peer.to_owned(),
                    reply,
                }))
                .await
                .map_err(|_| gone())?;
            let run = answer.await.map_err(|_| gone())??;
            Ok(Answer::Started {
                run,
                run_dir: shared.status().run_dir,
            })
        }
        Request::Pause => {
            if !matches!(shared.phase(), Phase::Running { .. }) {
                return Err(ProtocolError::new("not_running", "no mission is running"));
            }
            // A flying MAV cannot wait on the ground's pause: it would land
            // by itself within 15 s while the mission believed it airborne;
            // nor can a launch, once its motors may spin in the hand. The
            // rule is the supervisor's own (`pause_allowed`), on what its
            // status shows; the supervisor asks it again before it holds.
            let refused = shared
                .live_status()
                .is_some_and(|s| !pause_allowed(s.state, s.custody, s.motors_commanded));
            if refused {
                return Err(ProtocolError::new(
                    "flying",
                    "the launch is under way or the MAV is flying: a pause is refused; abort lands it",
                ));
            }
            journal_first(shared, &record("pause")).await?;
            shared.pause.send_replace(true);
            Ok(Answer::Paused {
                paused: true,
                note: Some(PAUSE_NOTE.to_owned()),
            })
        }
        Request::Resume => {
            journal_first(shared, &record("resume")).await?;
            shared.pause.send_replace(false);
            Ok(Answer::Paused {
                paused: false,
                note: None,
            })
        }
        Request::Confirm { what, custody } => {
            if let Phase::Holding { reason, .. } = shared.phase() {
                if what == Some(ConfirmWhat::Gate) {
                    return Err(ProtocolError::new(
                        "not_waiting",
                        format!(
                            "no gate waits: the daemon holds ({reason}); `confirm --hold` releases it"
                        ),
                    ));
                }
                // The main loop owns the devices: the arm comes home first.
                let (reply, answer) = oneshot::channel();
                main_loop
                    .send(LoopRequest::ReleaseHold(ReleaseRequest {
                        peer: peer.to_owned(),
                        asserted: custody,
                        reply,
                    }))
                    .await
                    .map_err(|_| gone())?;
                return answer.await.map_err(|_| gone())?;
            }
            confirm_gate(shared, peer, what).await
        }
    }
}

/// A gate's confirmation for the running mission.
async fn confirm_gate(
    shared: &Shared,
    peer: &str,
    what: Option<ConfirmWhat>,
) -> Result<Answer, ProtocolError> {
    if what == Some(ConfirmWhat::Hold) {
        return Err(ProtocolError::new(
            "not_holding",
            "the daemon holds for nothing; a gate is confirmed with `confirm`",
        ));
    }
    let waiting = shared
        .live_status()
        .and_then(|s| s.holding)
        .filter(|h| h.starts_with(WAITING_FOR_CONFIRM));
    let sender = shared.control();
    match (waiting, sender) {
        (Some(gate), Some(tx)) => {
            journal_first(
                shared,
                &JournalRecord::operator(format!("confirm: {gate}"), peer),
            )
            .await?;
            if tx.send(Control::Confirm).is_ok() {
                Ok(Answer::Confirmed { confirmed: gate })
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
