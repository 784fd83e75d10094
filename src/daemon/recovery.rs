//! What the daemon finds at start in the last run's journal: nothing to
//! hold for (the run ended idle, or an operator released its hold), or a
//! hold with what the records say: the state entered last and its step,
//! and the MAV's last known custody. Records are read back as the typed
//! values they were written from, never as prose.

use mavlaunch_hal::Device;
use std::path::{Path, PathBuf};

use super::core::{DamagedJournal, Phase};
use super::record::JournalRecord;
use crate::journal::{self, JournalError};
use crate::supervisor::Custody;
use crate::supervisor::events::{Event, EventKind, SENT};
use crate::supervisor::graph::StateId;

/// One record of a run's journal, typed.
#[derive(Debug, Clone)]
pub enum Record {
    Daemon(JournalRecord),
    Event(Event),
    /// Well framed, but neither: a newer writer's record, shown, not used.
    Other(serde_json::Value),
}

impl Record {
    pub fn parse(value: serde_json::Value) -> Record {
        if let Ok(r) = serde_json::from_value::<JournalRecord>(value.clone())
            && (value.get("t_s").is_none() || !matches!(r, JournalRecord::Operator { .. }))
        {
            return Record::Daemon(r);
        }
        match serde_json::from_value::<Event>(value.clone()) {
            Ok(e) => Record::Event(e),
            Err(_) => Record::Other(value),
        }
    }
}

/// Where a run that was cut off had got to, from its records.
#[derive(Debug, Clone, PartialEq)]
pub struct CutOff {
    /// The state entered last (`Init` when no transition was recorded).
    pub state: StateId,
    /// The step of that state begun last, if any.
    pub step: Option<String>,
    /// The MAV's last known custody; `None` when no record survives or a
    /// gripper command was under way.
    pub custody: Option<Custody>,
    /// A gripper command sent whose result was never recorded.
    pub gripper_under_way: Option<String>,
}

/// Reads where a cut-off run had got to.
pub fn cut_off(records: &[Record]) -> CutOff {
    let events: Vec<&Event> = records
        .iter()
        .filter_map(|r| match r {
            Record::Event(e) => Some(e),
            _ => None,
        })
        .collect();
    let last_transition = events
        .iter()
        .rposition(|e| matches!(e.what, EventKind::Transition { .. }));
    let state = last_transition
        .and_then(|i| match &events[i].what {
            EventKind::Transition { to, .. } => Some(*to),
            _ => None,
        })
        .unwrap_or(StateId::Init);
    let since = last_transition.map_or(0, |i| i + 1);
    let step = events[since..].iter().rev().find_map(|e| match &e.what {
        EventKind::Step { step } => Some(step.clone()),
        _ => None,
    });
    // The last gripper command: sent and never answered means the fingers
    // may have moved either way.
    let gripper_under_way = events
        .iter()
        .rev()
        .find_map(|e| match &e.what {
            EventKind::Command {
                device,
                command,
                result,
            } if *device == Device::Gripper => Some((command.clone(), result == SENT)),
            _ => None,
        })
        .and_then(|(command, sent)| sent.then_some(command));
    let last_custody = events.iter().rev().find_map(|e| match e.what {
        EventKind::Custody { to, .. } => Some(to),
        _ => None,
    });
    // A run starts with the MAV docked: with records but no custody
    // change, it is still docked; with no record at all nothing is known.
    let custody = match (gripper_under_way.is_some(), last_custody) {
        (true, _) => None,
        (false, Some(Custody::Unknown)) => None,
        (false, Some(c)) => Some(c),
        (false, None) if records.is_empty() => None,
        (false, None) => Some(Custody::Docked),
    };
    CutOff {
        state,
        step,
        custody,
        gripper_under_way,
    }
}

/// The journal's records, typed, oldest first.
pub fn read_typed(path: &Path) -> Result<Vec<Record>, JournalError> {
    Ok(journal::read_records(path)?
        .into_iter()
        .map(Record::parse)
        .collect())
}

/// Why the last run ended with the disk full, if it did and no release of
/// its hold has followed: after a restart that hold is released only with
/// space back, as before it.
pub fn disk_full_at_last_end(state_dir: &Path) -> Option<String> {
    let run = journal::latest_run(state_dir).ok()??;
    let records = read_typed(&run.journal).ok()?;
    records.iter().rev().find_map(|r| match r {
        Record::Daemon(JournalRecord::HoldReleased { .. }) => Some(None),
        Record::Daemon(JournalRecord::RunEnd { disk_full, .. }) => Some(disk_full.clone()),
        _ => None,
    })?
}

/// What the last run's journal says: nothing to hold for, or a hold.
pub fn recover_last_run(state_dir: &Path) -> Result<Option<Phase>, JournalError> {
    let Some(run) = journal::latest_run(state_dir)? else {
        return Ok(None);
    };
    let dir: PathBuf = run.dir().to_owned();
    match journal::recover(&run.journal) {
        Ok(report) => {
            if let Some(torn) = &report.verify.torn {
                tracing::warn!(
                    "run {}: the journal's torn tail at byte {} ({}) was cut off{}",
                    run.run_id,
                    torn.offset_bytes,
                    torn.damage,
                    report.aside.as_ref().map_or(String::new(), |p| format!(
                        "; its bytes are kept in {}",
                        p.display()
                    ))
                );
            }
        }
        Err(JournalError::Corrupt {
            offset_bytes,
            damage,
            ..
        }) => {
            return Ok(Some(Phase::Holding {
                reason: format!(
                    "run {}: its journal is corrupt at byte {offset_bytes} ({damage}), so custody is unknown; check the gripper and the dock, put the MAV on its dock, then `confirm --hold --custody docked`: the damaged journal is kept read-only and a new run records the damage and the custody asserted",
                    run.run_id
                ),
                custody: None,
                run_dir: Some(dir),
                damaged: Some(DamagedJournal {
                    run_id: run.run_id.clone(),
                    journal: run.journal.clone(),
                    offset_bytes,
                    damage: damage.to_string(),
                }),
            }));
        }
        Err(e) => return Err(e),
    }
    let records = read_typed(&run.journal)?;
    // Operator requests made between runs follow the run's end: they say
    // nothing of how the run ended.
    let last = records
        .iter()
        .rev()
        .find(|r| !matches!(r, Record::Daemon(JournalRecord::Operator { .. })));
    match last {
        Some(Record::Daemon(JournalRecord::HoldReleased { .. })) => return Ok(None),
        Some(Record::Daemon(JournalRecord::RunEnd { custody, hold, .. })) => {
            return Ok(hold.as_ref().map(|reason| Phase::Holding {
                reason: format!("run {}: {reason}", run.run_id),
                custody: Some(*custody).filter(|c| *c != Custody::Unknown),
                run_dir: Some(dir.clone()),
                damaged: None,
            }));
        }
        _ => {}
    }
    let at = cut_off(&records);
    let place = match &at.step {
        Some(step) => format!("{}/{step}", at.state),
        None => at.state.to_string(),
    };
    let custody = match (&at.gripper_under_way, at.custody) {
        (Some(command), _) => format!(
            "the gripper's `{command}` was under way, so the MAV may be in the gripper or on its dock: custody unknown, check the gripper"
        ),
        (None, None) => "custody unknown: check the gripper and the dock".to_owned(),
        (None, Some(c)) => format!("the MAV was last {c}"),
    };
    Ok(Some(Phase::Holding {
        reason: format!(
            "run {} was cut off in {place} (crash, kill or power loss); {custody}; nothing moves until an operator confirms",
            run.run_id
        ),
        custody: at.custody,
        run_dir: Some(dir),
        damaged: None,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn ev(state: &str, what: serde_json::Value) -> Record {
        let mut v = json!({ "t_s": 1.0, "state": state });
        if let (Some(o), Some(w)) = (v.as_object_mut(), what.as_object()) {
            o.extend(w.clone());
        }
        Record::parse(v)
    }

    fn transition(from: &str, to: &str) -> Record {
        ev(
            from,
            json!({ "kind": "transition", "from": from, "to": to, "duration_s": 1.0, "reason": "done" }),
        )
    }

    #[test]
    fn the_state_entered_last_and_its_step() {
        let records = vec![
            Record::parse(json!({ "kind": "operator", "request": "start", "peer": "uid 0" })),
            ev("Init", json!({ "kind": "step", "step": "Connect" })),
            transition("Init", "Navigate"),
        ];
        let at = cut_off(&records);
        // Cut off in Navigate, not in Init where the last record was made.
        assert_eq!((at.state, at.step.as_deref()), (StateId::Navigate, None));
        assert_eq!(at.custody, Some(Custody::Docked));
        let mut more = records.clone();
        more.push(transition("Navigate", "Reconstruct"));
        more.push(ev(
            "Reconstruct",
            json!({ "kind": "step", "step": "MoveToView" }),
        ));
        let at = cut_off(&more);
        assert_eq!(
            (at.state, at.step.as_deref()),
            (StateId::Reconstruct, Some("MoveToView"))
        );
    }

    #[test]
    fn a_close_under_way_leaves_custody_unknown() {
        let close = "close 40 N 0.05 m/s (attempt 1)";
        let mut records = vec![
            transition("PlanLaunch", "PickUp"),
            ev(
                "PickUp/Grasp",
                json!({ "kind": "custody", "from": "docked", "to": "unknown" }),
            ),
            ev(
                "PickUp/Grasp",
                json!({ "kind": "command", "device": "gripper", "command": close, "result": "sent" }),
            ),
        ];
        let at = cut_off(&records);
        assert_eq!(at.custody, None);
        assert_eq!(at.gripper_under_way.as_deref(), Some(close));
        // Answered, and grasped: gripped.
        records.push(ev(
            "PickUp/Grasp",
            json!({ "kind": "command", "device": "gripper", "command": close, "result": "ok" }),
        ));
        records.push(ev(
            "PickUp/Verify",
            json!({ "kind": "custody", "from": "unknown", "to": "gripped" }),
        ));
        let at = cut_off(&records);
        assert_eq!(
            (at.custody, at.gripper_under_way),
            (Some(Custody::Gripped), None)
        );
    }

    #[test]
    fn no_record_means_no_custody() {
        assert_eq!(cut_off(&[]).custody, None);
    }
}
