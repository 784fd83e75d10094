//! Releasing a hold (`confirm --hold`): the operator's word checked (the
//! MAV on its dock, and said so wherever custody is unknown), space back
//! after a full disk, the person's part done, then the arm brought home
//! with the retract a mission's end uses, planned in the map the run
//! left, before the daemon says idle. Where the arm cannot come home by
//! itself the hold stays and says what to do: the daemon is never idle
//! with the arm away from rest.
//!
//! The way home runs as a task that owns the devices, as a mission does,
//! so the socket stays served and an abort stops the arm (the abort line
//! is the release's while it runs).

use std::sync::Arc;
use std::time::Duration;

use tokio::sync::mpsc;

use mavlaunch_hal::device::Devices;

use super::core::{Core, DamagedJournal, LastRun, Phase, ReleaseRequest, WatchSink, lock};
use super::protocol::ProtocolError;
use super::record::JournalRecord;
use super::reply::Answer;
use crate::config::Carrier;
use crate::journal::Durability;
use crate::supervisor::context::Ctx;
use crate::supervisor::events::Recorder;
use crate::supervisor::retract::{Retracted, retract_after_hold, stays_without_a_map};
use crate::supervisor::states::at_joints;
use crate::supervisor::{AbortLine, Custody};

/// How long the arm may take to say where it is.
const ARM_STATE_TIMEOUT: Duration = Duration::from_secs(5);

/// A release under way: the task bringing the arm home, and what its end
/// settles.
pub struct Releasing {
    pub task: tokio::task::JoinHandle<Home>,
    request: ReleaseRequest,
    /// The hold being released.
    reason: String,
    run_dir: Option<std::path::PathBuf>,
    damaged: Option<DamagedJournal>,
}

/// How the way home ended, with the devices back.
pub struct Home {
    devices: Devices,
    last: Option<LastRun>,
    result: Result<Retracted, HomeError>,
}

/// Why the arm could not be brought home.
#[derive(Debug, thiserror::Error)]
pub enum HomeError {
    /// The arm did not say where it is.
    #[error("reading the arm's state: {0}")]
    ArmState(#[source] mavlaunch_hal::Error),
    /// The arm did not answer in time.
    #[error("the arm did not say where it is within {} s", .0.as_secs())]
    ArmStateTimeout(Duration),
    /// The retract faulted.
    #[error("{0}")]
    Fault(crate::supervisor::fault::Fault),
}

/// Why a hold's release could not be recorded.
#[derive(Debug, thiserror::Error)]
enum RecordError {
    /// The recovery run's journal could not be made or written.
    #[error(transparent)]
    RecoveryRun(#[from] crate::journal::JournalError),
    /// The last run's journal did not take the release.
    #[error(transparent)]
    Journal(#[from] crate::journal::writer::WriteError),
}

fn reply(request: ReleaseRequest, answer: Result<Answer, ProtocolError>) {
    // A client that went away no longer needs the answer.
    let _ = request.reply.send(answer);
}

/// Why a release is refused before anything moves, if it is: the MAV
/// must be asserted docked where nothing else says it is.
fn custody_refusal(
    reason: &str,
    custody: Option<Custody>,
    damaged: Option<&DamagedJournal>,
    asserted: Option<Custody>,
) -> Option<ProtocolError> {
    if let Some(damaged) = damaged {
        return (asserted != Some(Custody::Docked)).then(|| ProtocolError::new(
            "custody_unknown",
            format!(
                "run {}'s journal is damaged, so nothing says where the MAV is: check the gripper and the dock, put the MAV on its dock, then `confirm --hold --custody docked`",
                damaged.run_id
            ),
        ));
    }
    if asserted.is_some_and(|c| c != Custody::Docked) {
        return Some(ProtocolError::new(
            "not_docked",
            "a hold is released with the MAV on its dock: put it there, then `confirm --hold --custody docked`",
        ));
    }
    if custody.is_none() && asserted.is_none() {
        return Some(ProtocolError::new(
            "custody_unknown",
            format!(
                "custody is unknown ({reason}): nothing says whether the MAV is in the gripper or on its dock; check both, put the MAV on its dock, then `confirm --hold --custody docked`"
            ),
        ));
    }
    None
}

impl Core {
    /// Begins releasing the hold for `request`: refused at once (and
    /// answered) when the daemon does not hold, custody is not asserted
    /// where it must be, the disk is still full, or the request cannot be
    /// recorded; else the way home, as a task.
    pub fn begin_release(&mut self, request: ReleaseRequest) -> Option<Releasing> {
        let Phase::Holding {
            reason,
            custody,
            run_dir,
            damaged,
        } = self.shared.phase()
        else {
            reply(
                request,
                Err(ProtocolError::new(
                    "not_holding",
                    "the daemon holds for nothing; a gate is confirmed with `confirm`",
                )),
            );
            return None;
        };
        if let Some(e) = custody_refusal(&reason, custody, damaged.as_ref(), request.asserted) {
            reply(request, Err(e));
            return None;
        }
        if let Some(why) = self.shared.disk_full_reason()
            && let Err(e) = self.check_space()
        {
            let e = ProtocolError::new(
                "disk_full",
                format!(
                    "the hold stays: the disk is still full ({why}); {}",
                    e.message
                ),
            );
            reply(request, Err(e));
            return None;
        }
        // The request first (a damaged journal's release is recorded in the
        // new run it opens), so that one that cannot be recorded moves
        // nothing.
        if damaged.is_none() {
            let record = JournalRecord::operator(
                format!("confirm --hold ({reason}): the arm home first"),
                request.peer.clone(),
            );
            if let Err(e) = self
                .shared
                .journal
                .append_blocking(record.to_value(), Durability::Sync)
            {
                tracing::error!("journaling a hold's release: {e}");
                let e = ProtocolError::new(
                    "journal",
                    format!("the release could not be recorded, so the hold stays: {e}"),
                );
                reply(request, Err(e));
                return None;
            }
        }
        let Some(devices) = self.devices.take() else {
            reply(
                request,
                Err(ProtocolError::new(
                    "no_devices",
                    "the devices are not connected",
                )),
            );
            return None;
        };
        // The person's part (on the simulated carrier: the MAV taken out of
        // the hand and set on its dock), which the operator asserts done.
        if let Some(f) = lock(&self.shared.on_release_hold).as_ref() {
            f();
        }
        let (line, aborts) = AbortLine::channel(devices.arm.stop_line().into_iter().collect());
        self.shared.set_abort_line(Some(line));
        let task = tokio::spawn(bring_home(
            devices,
            self.carrier.clone(),
            self.last.take(),
            self.seed,
            self.shared.clone(),
            aborts,
        ));
        Some(Releasing {
            task,
            request,
            reason,
            run_dir,
            damaged,
        })
    }

    /// Settles a release's end: idle with the arm at rest, recorded, or
    /// the hold kept with what to do.
    pub fn finish_release(
        &mut self,
        releasing: Releasing,
        home: Result<Home, tokio::task::JoinError>,
    ) {
        self.shared.set_abort_line(None);
        let Releasing {
            request,
            reason,
            run_dir,
            damaged,
            ..
        } = releasing;
        let result = match home {
            Ok(home) => {
                self.devices = Some(home.devices);
                self.last = home.last;
                home.result
            }
            Err(e) => {
                // The task panicked: the devices are gone with it.
                let why = format!("bringing the arm home failed: {e}");
                tracing::error!("{why}");
                self.shared.set_phase(Phase::Holding {
                    reason: why.clone(),
                    custody: Some(Custody::Docked),
                    run_dir,
                    damaged: None,
                });
                reply(request, Err(ProtocolError::new("internal", why)));
                return;
            }
        };
        let arm = match result {
            Ok(Retracted::AtRest) => "at rest",
            Ok(Retracted::Moved) => "brought to rest",
            Ok(Retracted::Stays(why)) => {
                tracing::warn!("the hold stays: {why}");
                self.shared.set_phase(Phase::Holding {
                    reason: why.clone(),
                    custody: Some(Custody::Docked),
                    run_dir,
                    damaged,
                });
                reply(
                    request,
                    Err(ProtocolError::new(
                        "arm_away",
                        format!("the hold stays: {why}"),
                    )),
                );
                return;
            }
            Err(e) => {
                let why = format!("the arm could not be brought home: {e}");
                tracing::error!("{why}; the hold stays");
                self.shared.set_phase(Phase::Holding {
                    reason: format!("{why}; check the arm, then `confirm --hold`"),
                    custody: Some(Custody::Docked),
                    run_dir,
                    damaged,
                });
                reply(request, Err(ProtocolError::new("arm_fault", why)));
                return;
            }
        };
        let peer = request.peer.clone();
        let released = match &damaged {
            Some(damaged) => self
                .shared
                .open_recovery_run(damaged, &reason, &peer)
                .map_err(RecordError::from)
                .map(|dir| Answer::ReleasedHold {
                    released_hold: reason.clone(),
                    arm: arm.to_owned(),
                    damaged_journal: Some(
                        damaged
                            .journal
                            .with_file_name(crate::journal::DAMAGED_JOURNAL_FILE)
                            .display()
                            .to_string(),
                    ),
                    recorded_in: Some(dir.display().to_string()),
                }),
            None => self
                .shared
                .journal
                .append_blocking(
                    JournalRecord::HoldReleased {
                        reason: reason.clone(),
                        peer: peer.clone(),
                        custody: request.asserted,
                        arm: Some(arm.to_owned()),
                    }
                    .to_value(),
                    Durability::Sync,
                )
                .map(|_| Answer::ReleasedHold {
                    released_hold: reason.clone(),
                    arm: arm.to_owned(),
                    damaged_journal: None,
                    recorded_in: None,
                })
                .map_err(RecordError::from),
        };
        match released {
            Ok(answer) => {
                self.shared.clear_disk_full();
                self.shared.set_phase(Phase::Idle);
                tracing::warn!(
                    "{peer} released the hold ({reason}); the arm {arm}: missions may start"
                );
                reply(request, Ok(answer));
            }
            Err(e) => {
                tracing::error!("journaling a hold's release: {e}");
                self.shared.set_phase(Phase::Holding {
                    reason,
                    custody: Some(Custody::Docked),
                    run_dir,
                    damaged,
                });
                reply(
                    request,
                    Err(ProtocolError::new(
                        "journal",
                        format!("the release could not be recorded, so the hold stays: {e}"),
                    )),
                );
            }
        }
    }
}

/// The arm home: nothing to do when it is at rest already; else, with
/// the last run's map, the retract as after a mission (an abort stops it
/// where it is); without one (the daemon restarted since), it stays, and
/// the answer says what to do.
async fn bring_home(
    mut devices: Devices,
    carrier: Arc<Carrier>,
    last: Option<LastRun>,
    seed: u64,
    shared: Arc<super::core::Shared>,
    mut aborts: mpsc::UnboundedReceiver<String>,
) -> Home {
    let rest = devices
        .arm
        .named_configuration("rest")
        .unwrap_or(crate::launch::REST_JOINTS);
    let at = match tokio::time::timeout(ARM_STATE_TIMEOUT, devices.arm.state()).await {
        Ok(Ok(state)) => state.positions_rad,
        Ok(Err(e)) => {
            return Home {
                devices,
                last,
                result: Err(HomeError::ArmState(e)),
            };
        }
        Err(_) => {
            return Home {
                devices,
                last,
                result: Err(HomeError::ArmStateTimeout(ARM_STATE_TIMEOUT)),
            };
        }
    };
    if at_joints(&at, &rest) {
        return Home {
            devices,
            last,
            result: Ok(Retracted::AtRest),
        };
    }
    let Some(last) = last else {
        return Home {
            devices,
            last: None,
            result: Ok(Retracted::Stays(stays_without_a_map(&at))),
        };
    };
    let recorder = Recorder::in_memory()
        .with_sink(Box::new(super::core::JournalSink(shared.journal.clone())))
        .with_sink(Box::new(WatchSink(shared.watchers.clone())));
    let (_control, control_rx) = mpsc::unbounded_channel();
    let (mut ctx, _status) = Ctx::new(
        devices,
        carrier,
        last.mission.clone(),
        recorder,
        control_rx,
        seed,
    );
    ctx.recovery = last.recovery.clone();
    ctx.heartbeat = shared.heartbeat.clone();
    let outcome = {
        let work = retract_after_hold(&mut ctx, last.ended_in);
        tokio::pin!(work);
        tokio::select! {
            r = &mut work => Ok(r.map_err(HomeError::Fault)),
            Some(reason) = aborts.recv() => Err(reason),
        }
    };
    let result = match outcome {
        Ok(r) => r,
        Err(reason) => {
            // The stop line stopped the arm already; the motion's future,
            // dropped, commanded its stop too: this one's answer adds nothing.
            let _ = tokio::time::timeout(ARM_STATE_TIMEOUT, ctx.devices.arm.stop()).await;
            Ok(Retracted::Stays(format!(
                "the way home was aborted ({reason}): the arm stopped where it was; `confirm --hold` tries again"
            )))
        }
    };
    Home {
        devices: ctx.devices,
        last: Some(last),
        result,
    }
}

/// The release's end (never, when none is under way).
pub async fn wait_releasing(
    releasing: &mut Option<Releasing>,
) -> Result<Home, tokio::task::JoinError> {
    match releasing {
        Some(r) => (&mut r.task).await,
        None => std::future::pending().await,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unknown_custody_needs_the_operators_word() {
        let e = custody_refusal("run 1 was cut off in PickUp/Grasp", None, None, None)
            .expect("refused");
        assert_eq!(e.code, "custody_unknown");
        assert!(e.message.contains("--custody docked"), "{}", e.message);
        assert!(custody_refusal("x", None, None, Some(Custody::Docked)).is_none());
        // Known custody: the MAV landed away from the dock, put back.
        assert!(custody_refusal("x", Some(Custody::Landed), None, None).is_none());
        assert_eq!(
            custody_refusal("x", Some(Custody::Landed), None, Some(Custody::Gripped))
                .map(|e| e.code),
            Some("not_docked")
        );
    }
}
