//! The records the daemon itself writes into a run's journal, beside the
//! supervisor's events: one type, written and read back. On disk each is
//! a JSON object tagged by `kind`, its keys sorted (it goes through a JSON
//! value), as the daemon has always written them. Fields an older daemon
//! may not have written read as their defaults, so old journals still
//! read; a kind this daemon does not know is left to the reader's
//! fallback ([`super::recovery::Record::Other`]).

use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::supervisor::Custody;
use crate::supervisor::graph::StateId;

/// A record of the daemon's in a run's journal.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum JournalRecord {
    /// An operator's request with its peer.
    Operator {
        #[serde(default)]
        request: String,
        #[serde(default)]
        peer: String,
    },
    /// The run ended (`hold`: why the daemon held after it).
    RunEnd {
        #[serde(default)]
        state: Option<StateId>,
        custody: Custody,
        #[serde(default)]
        exit_code: u8,
        #[serde(default)]
        fault: Option<String>,
        #[serde(default)]
        hold: Option<String>,
        /// Why the disk counted as full when the run ended, if it did.
        #[serde(default)]
        disk_full: Option<String>,
        #[serde(default)]
        run_dir: Option<String>,
    },
    /// An operator released the hold (`custody`: what they asserted; `arm`:
    /// where the arm was brought, when it was).
    HoldReleased {
        #[serde(default)]
        reason: String,
        #[serde(default)]
        peer: String,
        #[serde(default)]
        custody: Option<Custody>,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        arm: Option<String>,
    },
    /// The first record of a recovery run: the damaged journal it leaves,
    /// where that is kept, and who asserted the custody.
    JournalDamaged {
        #[serde(default)]
        run: String,
        #[serde(default)]
        journal: String,
        #[serde(default)]
        offset_bytes: u64,
        #[serde(default)]
        damage: String,
        #[serde(default)]
        peer: String,
    },
    /// A product file of the run that could not be written.
    FileFailed {
        #[serde(default)]
        file: String,
        #[serde(default)]
        error: String,
        #[serde(default)]
        out_of_space: bool,
    },
    /// The runs the retention policy deleted before this one, and the
    /// policy.
    Retention {
        #[serde(default)]
        deleted: Vec<DeletedRun>,
        #[serde(default)]
        keep_runs: usize,
        #[serde(default)]
        keep_bytes: u64,
    },
}

/// One run the retention policy deleted.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct DeletedRun {
    pub run: String,
    pub bytes: u64,
}

impl JournalRecord {
    /// An operator's request from `peer`.
    pub fn operator(request: impl Into<String>, peer: impl Into<String>) -> Self {
        JournalRecord::Operator {
            request: request.into(),
            peer: peer.into(),
        }
    }

    /// The record as the journal takes it.
    pub fn to_value(&self) -> Value {
        serde_json::to_value(self).unwrap_or(Value::Null)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    /// What the daemon wrote as JSON literals, byte for byte, and what
    /// reads back.
    #[test]
    fn records_are_written_as_before_and_read_back() {
        let cases = [
            (
                JournalRecord::operator("pause", "uid 0"),
                r#"{"kind":"operator","peer":"uid 0","request":"pause"}"#,
            ),
            (
                JournalRecord::RunEnd {
                    state: Some(StateId::Done),
                    custody: Custody::Docked,
                    exit_code: 0,
                    fault: None,
                    hold: None,
                    disk_full: None,
                    run_dir: Some("/r".into()),
                },
                r#"{"custody":"docked","disk_full":null,"exit_code":0,"fault":null,"hold":null,"kind":"run_end","run_dir":"/r","state":"done"}"#,
            ),
            (
                JournalRecord::HoldReleased {
                    reason: "r".into(),
                    peer: "p".into(),
                    custody: None,
                    arm: Some("at rest".into()),
                },
                r#"{"arm":"at rest","custody":null,"kind":"hold_released","peer":"p","reason":"r"}"#,
            ),
            (
                JournalRecord::HoldReleased {
                    reason: "r".into(),
                    peer: "p".into(),
                    custody: Some(Custody::Docked),
                    arm: None,
                },
                r#"{"custody":"docked","kind":"hold_released","peer":"p","reason":"r"}"#,
            ),
            (
                JournalRecord::JournalDamaged {
                    run: "0001".into(),
                    journal: "/j".into(),
                    offset_bytes: 42,
                    damage: "crc".into(),
                    peer: "p".into(),
                },
                r#"{"damage":"crc","journal":"/j","kind":"journal_damaged","offset_bytes":42,"peer":"p","run":"0001"}"#,
            ),
            (
                JournalRecord::FileFailed {
                    file: "map.bt".into(),
                    error: "no space".into(),
                    out_of_space: true,
                },
                r#"{"error":"no space","file":"map.bt","kind":"file_failed","out_of_space":true}"#,
            ),
            (
                JournalRecord::Retention {
                    deleted: vec![DeletedRun {
                        run: "0001".into(),
                        bytes: 9,
                    }],
                    keep_runs: 3,
                    keep_bytes: 10,
                },
                r#"{"deleted":[{"bytes":9,"run":"0001"}],"keep_bytes":10,"keep_runs":3,"kind":"retention"}"#,
            ),
        ];
        for (record, line) in cases {
            assert_eq!(record.to_value().to_string(), line);
            let back: JournalRecord = serde_json::from_str(line).unwrap();
            assert_eq!(back, record, "{line}");
        }
    }

    /// An older daemon's `run_end` carried less; it reads all the same.
    #[test]
    fn an_older_run_end_reads() {
        let old: JournalRecord =
            serde_json::from_value(json!({ "kind": "run_end", "custody": "gripped" })).unwrap();
        assert!(matches!(
            old,
            JournalRecord::RunEnd {
                custody: Custody::Gripped,
                hold: None,
                ..
            }
        ));
        assert!(serde_json::from_value::<JournalRecord>(json!({ "kind": "newer" })).is_err());
    }
}
