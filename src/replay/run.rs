//! One replay: the run folder's record read back, the mission rebuilt
//! from the files it was run from (changed as asked), the supervisor run
//! over the replay devices, and its events set against the run's.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use tokio::sync::mpsc;

use serde_json::Value;

use super::operator::{Operator, Script};
use super::record::{self, Clock, Header, REPLAY_FILE, ReadEntry, RecordError, SourceFile};
use super::serve::{self, Pace, Shared};
use crate::config::{self, Carrier, Format, Mission};
use crate::mission_run::{self, Gates, Setup};
use crate::run_folder::{EVENTS_FILE, Record, RunFolder, RunFolderError};
use crate::supervisor::Outcome;
use crate::supervisor::events::Event;

/// The most of `events.jsonl` replay reads.
const MAX_EVENTS_BYTES: u64 = 256 << 20;

/// Why a replay could not be made (a replay that differs is a result).
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    #[error(transparent)]
    Record(#[from] RecordError),
    #[error("{}:{line}: {what}", path.display())]
    Events {
        path: PathBuf,
        line: usize,
        what: String,
    },
    #[error("{}: {what}", path.display())]
    Summary { path: PathBuf, what: String },
    /// The recorded (or overriding) mission or carrier does not load.
    #[error("{0}")]
    Config(String),
    #[error("--set {set}: {what}")]
    Set { set: String, what: String },
    #[error("the replay's run folder: {0}")]
    Folder(#[from] RunFolderError),
    /// The run's operator did what replay cannot play back yet.
    #[error("events.jsonl: {0}")]
    Operator(#[source] super::operator::NotReplayable),
}

/// The launch pose a run chose: world position (m) and yaw (degrees).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Launch {
    pub xyz_m: [f64; 3],
    pub yaw_deg: f64,
}

/// A run folder read for replay.
#[derive(Debug)]
pub struct Loaded {
    pub dir: PathBuf,
    pub header: Header,
    pub entries: Vec<ReadEntry>,
    /// The run's events, as `events.jsonl` has them.
    pub events: Vec<Value>,
    /// The launch pose of `summary.json`, if the run chose one.
    pub launch: Option<Launch>,
}

/// How to replay.
#[derive(Debug, Clone, Default)]
pub struct ReplayOptions {
    /// Replaces the recorded mission file (`--mission`).
    pub mission: Option<SourceFile>,
    /// `key.path=value` changes to the mission (`--set`, TOML missions).
    pub sets: Vec<String>,
    /// Recorded seconds per wall second; `None` as fast as possible.
    pub speed: Option<f64>,
    /// Whether the replay is recorded (`run.mcap`) and streamed live.
    pub record: Record,
}

/// The first event where replay and run part.
#[derive(Debug, Clone, PartialEq)]
pub struct Difference {
    /// Zero-based, in `events.jsonl`'s order.
    pub index: usize,
    /// `None`: the run's record ended here.
    pub expected: Option<Value>,
    /// `None`: the replay's record ended here.
    pub got: Option<Value>,
}

/// What a replay found.
#[derive(Debug)]
pub struct Replayed {
    pub events_expected: usize,
    pub events_got: usize,
    pub first_difference: Option<Difference>,
    /// The first call the replay devices could not answer from the record.
    pub divergence: Option<String>,
    /// Recorded device replies served.
    pub replies_served: u64,
    pub launch_expected: Option<Launch>,
    pub launch_got: Option<Launch>,
    pub outcome: Outcome,
}

impl Replayed {
    /// Whether the replay took the same decisions as the run.
    pub fn reproduced(&self) -> bool {
        self.first_difference.is_none()
            && self.divergence.is_none()
            && self.launch_expected == self.launch_got
    }
}

/// An event with its times left out (they are the run clock's, which
/// replay reproduces only where a device answered): what is compared.
pub fn comparable(mut event: Value) -> Value {
    if let Some(o) = event.as_object_mut() {
        o.remove("t_s");
        if o.get("kind").and_then(Value::as_str) == Some("transition") {
            o.remove("duration_s");
        }
        // Older builds did not write a fault's `error_kind`; the error's
        // text, compared, names the kind already.
        if o.get("kind").and_then(Value::as_str) == Some("fault") {
            o.remove("error_kind");
        }
    }
    event
}

/// The first difference between two event lists, compared as
/// [`comparable`] makes them.
pub fn first_difference(expected: &[Value], got: &[Value]) -> Option<Difference> {
    let n = expected.len().max(got.len());
    (0..n).find_map(|i| {
        let (e, g) = (
            expected.get(i).cloned().map(comparable),
            got.get(i).cloned().map(comparable),
        );
        (e != g).then_some(Difference {
            index: i,
            expected: e,
            got: g,
        })
    })
}

/// Reads what replay needs from `dir`: the record, the run's events and
/// its summary's launch pose.
///
/// # Errors
/// A file is missing, damaged or cut short; each error names its file.
pub fn load(dir: &Path) -> Result<Loaded, ReplayError> {
    let (header, entries) = record::read(&dir.join(REPLAY_FILE))?;
    let path = dir.join(EVENTS_FILE);
    let text = crate::input::read_regular_text(&path, MAX_EVENTS_BYTES).map_err(|e| {
        ReplayError::Events {
            path: path.clone(),
            line: 0,
            what: e.to_string(),
        }
    })?;
    let mut events = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let v: Value = serde_json::from_str(line).map_err(|e| ReplayError::Events {
            path: path.clone(),
            line: i + 1,
            what: format!("not an event: {e}"),
        })?;
        if serde_json::from_value::<Event>(v.clone()).is_err() {
            return Err(ReplayError::Events {
                path: path.clone(),
                line: i + 1,
                what: "not an event of this build's record".into(),
            });
        }
        events.push(v);
    }
    let path = dir.join("summary.json");
    let text =
        crate::input::read_regular_text(&path, 16 << 20).map_err(|e| ReplayError::Summary {
            path: path.clone(),
            what: e.to_string(),
        })?;
    let summary: Value = serde_json::from_str(&text).map_err(|e| ReplayError::Summary {
        path: path.clone(),
        what: e.to_string(),
    })?;
    let launch = &summary["launch"];
    let launch = match (launch["xyz_m"].as_array(), launch["yaw_deg"].as_f64()) {
        (Some(xyz), Some(yaw_deg)) if xyz.len() == 3 => {
            let at = |k: usize| xyz[k].as_f64();
            match (at(0), at(1), at(2)) {
                (Some(x), Some(y), Some(z)) => Some(Launch {
                    xyz_m: [x, y, z],
                    yaw_deg,
                }),
                _ => {
                    return Err(ReplayError::Summary {
                        path,
                        what: "launch.xyz_m: not three numbers".into(),
                    });
                }
            }
        }
        _ => None,
    };
    Ok(Loaded {
        dir: dir.to_owned(),
        header,
        entries,
        events,
        launch,
    })
}

fn errors_text(errors: &config::ConfigErrors) -> String {
    errors
        .iter()
        .map(ToString::to_string)
        .collect::<Vec<_>>()
        .join("\n")
}

/// The format a file's name implies.
fn format_of(name: &str) -> Result<Format, ReplayError> {
    Format::from_path(Path::new(name))
        .ok_or_else(|| ReplayError::Config(format!("{name}: not a .toml, .yaml or .yml file")))
}

/// `text` (a TOML mission) with each `key.path=value` set.
///
/// # Errors
/// The mission is not TOML, a `--set` is not `key=value`, its value is
/// not a TOML value, or its path runs through a key that is not a table.
pub fn apply_sets(text: &str, name: &str, sets: &[String]) -> Result<String, ReplayError> {
    if sets.is_empty() {
        return Ok(text.to_owned());
    }
    let set_error = |set: &str, what: String| ReplayError::Set {
        set: set.to_owned(),
        what,
    };
    if format_of(name)? != Format::Toml {
        return Err(set_error(
            &sets[0],
            format!("{name} is not TOML: give a changed mission file with --mission instead"),
        ));
    }
    let mut doc: toml_edit::DocumentMut = text
        .parse()
        .map_err(|e| ReplayError::Config(format!("{name}: {e}")))?;
    for set in sets {
        let Some((key, value)) = set.split_once('=') else {
            return Err(set_error(set, "not key.path=value".into()));
        };
        let value: toml_edit::Value = value
            .trim()
            .parse()
            .map_err(|e| set_error(set, format!("the value is not TOML: {e}")))?;
        let path: Vec<&str> = key.trim().split('.').collect();
        let Some((last, tables)) = path.split_last() else {
            return Err(set_error(set, "no key".into()));
        };
        if path.iter().any(|k| k.is_empty()) {
            return Err(set_error(set, "an empty key in the path".into()));
        }
        let mut table: &mut dyn toml_edit::TableLike = doc.as_table_mut();
        for (depth, k) in tables.iter().enumerate() {
            let item = table.entry(k).or_insert(toml_edit::table());
            table = item.as_table_like_mut().ok_or_else(|| {
                set_error(
                    set,
                    format!("{} is not a table in {name}", path[..=depth].join(".")),
                )
            })?;
        }
        table.insert(last, toml_edit::Item::Value(value));
    }
    Ok(doc.to_string())
}

/// The carrier and mission of the record, the mission changed as
/// `options` ask.
///
/// # Errors
/// Either does not load; every problem is in the message.
pub fn configuration(
    header: &Header,
    options: &ReplayOptions,
) -> Result<(Carrier, Mission), ReplayError> {
    let carrier = match &header.carrier {
        None => Carrier::builtin(),
        Some(file) => config::carrier_from_str(&file.text, &file.name, format_of(&file.name)?)
            .map_err(|e| ReplayError::Config(errors_text(&e)))?,
    };
    let source = options.mission.as_ref().unwrap_or(&header.mission);
    let text = apply_sets(&source.text, &source.name, &options.sets)?;
    let name = if options.sets.is_empty() {
        source.name.clone()
    } else {
        format!("{} (with --set)", source.name)
    };
    let mission =
        config::mission_for_carrier_from_str(&text, &name, format_of(&source.name)?, &carrier)
            .map_err(|e| ReplayError::Config(errors_text(&e)))?;
    Ok((carrier, mission))
}

/// Replays `loaded` into the run folder `out`: on the current runtime,
/// which should run on a paused clock (then the replay is deterministic
/// and as fast as the decisions can be recomputed).
///
/// # Errors
/// The configuration does not load or the folder cannot be made.
pub async fn replay(
    loaded: Loaded,
    out: &Path,
    options: ReplayOptions,
) -> Result<Replayed, ReplayError> {
    let (carrier, mission) = configuration(&loaded.header, &options)?;
    let folder = RunFolder::create_with(out, options.record.clone())?;
    let pace = Pace {
        clock: Clock {
            zero: folder.start(),
        },
        speed: options.speed,
        wall_zero: std::time::Instant::now(),
    };
    let shared = Shared::new(pace);
    // The run's operator, played back (below).
    let mut script = Script::of(&loaded.events).map_err(ReplayError::Operator)?;
    script.count_calls(&loaded.entries);
    let devices = serve::devices(&loaded.header, loaded.entries, &shared);
    let seed = loaded.header.seed;
    // The run's operator, played back: a daemon's run was started and its
    // gates confirmed by one; any run may have been aborted by one.
    let (control, gates) = mpsc::unbounded_channel();
    let operator = Operator::new(&script, control);
    let served = shared.clone();
    operator.set_asked(Box::new(move || served.served()));
    let setup = Setup {
        carrier: Arc::new(carrier),
        mission: Arc::new(mission),
        seed,
        gates: if script.operator_gates {
            Gates::Operator(gates)
        } else {
            Gates::Themselves
        },
        source: None,
        capture: None,
        started_by: script.started_by.clone(),
    };
    let recorder = folder.recorder()?.with_sink(operator.sink());
    let prepared = mission_run::prepare(devices, &folder, recorder, setup);
    operator.set_abort_line(prepared.abort_line.clone());
    let following = operator.follow(prepared.status.clone());
    let mut ran = prepared.run().await;
    following.abort();
    let got: Vec<Value> = ran
        .ctx
        .recorder
        .events()
        .iter()
        .map(|e| serde_json::to_value(e).unwrap_or(Value::Null))
        .collect();
    let summary = ran.summary();
    let outcome = ran.outcome;
    drop(ran.ctx);
    folder.finish(summary)?;
    let launch_got = match (outcome.launch_xyz_m, outcome.launch_yaw_rad) {
        (Some(xyz_m), Some(yaw)) => Some(Launch {
            xyz_m,
            yaw_deg: yaw.to_degrees(),
        }),
        _ => None,
    };
    Ok(Replayed {
        events_expected: loaded.events.len(),
        events_got: got.len(),
        first_difference: first_difference(&loaded.events, &got),
        divergence: shared.divergence().or_else(|| operator.divergence()),
        replies_served: shared.served(),
        launch_expected: loaded.launch,
        launch_got,
        outcome,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn times_are_left_out_of_the_comparison_and_the_rest_is_not() {
        let a = vec![
            json!({"t_s": 1.0, "state": "Init", "kind": "transition", "from": "Init", "to": "Navigate", "duration_s": 1.0, "reason": "done"}),
            json!({"t_s": 2.0, "state": "Navigate", "kind": "note", "message": "m", "data": {"x": 1}}),
        ];
        let mut b = a.clone();
        b[0]["t_s"] = json!(5.0);
        b[0]["duration_s"] = json!(5.0);
        b[1]["t_s"] = json!(9.0);
        assert_eq!(first_difference(&a, &b), None);
        b[1]["data"]["x"] = json!(2);
        let d = first_difference(&a, &b).unwrap();
        assert_eq!(d.index, 1);
        assert_eq!(d.got.unwrap()["data"]["x"], 2);
        let d = first_difference(&a, &a[..1]).unwrap();
        assert_eq!((d.index, d.got), (1, None));
    }

    #[test]
    fn a_set_changes_one_key_and_keeps_the_rest() {
        let text = "name = \"m\"\n[launch]\nvoxel_m = 0.05\nsearch = { radius_m = 0.3 }\n";
        let out = apply_sets(
            text,
            "m.toml",
            &[
                "launch.voxel_m=0.1".into(),
                "launch.search.radius_m = 0.2".into(),
            ],
        )
        .unwrap();
        let doc: toml_edit::DocumentMut = out.parse().unwrap();
        assert_eq!(doc["launch"]["voxel_m"].as_float(), Some(0.1));
        assert_eq!(doc["launch"]["search"]["radius_m"].as_float(), Some(0.2));
        assert_eq!(doc["name"].as_str(), Some("m"));
        assert!(matches!(
            apply_sets(text, "m.toml", &["name.x=1".into()]),
            Err(ReplayError::Set { .. })
        ));
        assert!(matches!(
            apply_sets(text, "m.yaml", &["launch.voxel_m=1".into()]),
            Err(ReplayError::Set { .. })
        ));
        assert!(matches!(
            apply_sets(text, "m.toml", &["launch.voxel_m".into()]),
            Err(ReplayError::Set { .. })
        ));
    }
}
