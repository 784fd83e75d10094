//! The run's recording (`run.mcap`): read back with the `mcap` crate's
//! reader, every topic present, the arm's transforms at 50 Hz or more
//! while it moves, and the same seed on paused time gives the same file.

use std::collections::BTreeMap;
use std::path::Path;

use serde_json::Value;

use mavlaunch::config::{self, Carrier};
use mavlaunch::local_run::run_local;
use mavlaunch::recording::{MCAP_FILE, TOPICS};
use mavlaunch::supervisor::StateId;

/// Every message of a recording, per topic: (log time, bytes).
type Decoded = BTreeMap<String, Vec<(u64, Vec<u8>)>>;

fn decode(path: &Path) -> Decoded {
    let bytes = std::fs::read(path).unwrap();
    let mut out = Decoded::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        out.entry(m.channel.topic.clone())
            .or_default()
            .push((m.log_time, m.data.into_owned()));
    }
    out
}

pub(crate) async fn lab_run(out: &Path, seed: u64) {
    let mission = config::load_mission("missions/lab-mockup.toml").unwrap();
    let scene = config::load_scene("missions/scenes/lab-mockup.toml").unwrap();
    let outcome = run_local(Carrier::builtin(), mission, scene, out, seed, |_, _| {})
        .await
        .unwrap();
    assert_eq!(outcome.state, StateId::Done, "{:?}", outcome.fault);
}

/// The run clock's time (ns) of each transition into a state, from /state.
fn entered(decoded: &Decoded) -> Vec<(u64, String)> {
    decoded["/state"]
        .iter()
        .filter_map(|(t, d)| {
            let v: Value = serde_json::from_slice(d).unwrap();
            (v["kind"] == "transition").then(|| (*t, v["to"].as_str().unwrap().to_owned()))
        })
        .collect()
}

#[tokio::test(start_paused = true)]
async fn a_run_is_recorded_whole_and_the_same_seed_records_the_same() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    lab_run(&a, 1).await;
    lab_run(&b, 1).await;

    let first = decode(&a.join(MCAP_FILE));
    for topic in TOPICS {
        assert!(
            first.get(topic).is_some_and(|m| !m.is_empty()),
            "no messages on {topic}: {:?}",
            first.keys().collect::<Vec<_>>()
        );
    }
    for (topic, messages) in &first {
        assert!(
            messages.windows(2).all(|w| w[0].0 <= w[1].0),
            "{topic}: log times go back"
        );
    }
    // The summary says what the recording holds, and nothing was dropped
    // on this run.
    let summary: Value =
        serde_json::from_slice(&std::fs::read(a.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["recording"]["dropped"], 0, "{summary}");
    assert_eq!(
        summary["recording"]["messages"]["/tf"].as_u64().unwrap(),
        first["/tf"].len() as u64
    );

    // While the arm carries the MAV along the launch path, /tf comes at
    // 50 Hz or more (the arm's reports, every 4 ms in the simulator).
    let states = entered(&first);
    let start = states
        .iter()
        .find(|(_, s)| s == "ExecuteLaunch")
        .map(|(t, _)| *t)
        .unwrap();
    let end = states
        .iter()
        .find(|(t, _)| *t > start)
        .map(|(t, _)| *t)
        .unwrap();
    let tf: Vec<u64> = first["/tf"]
        .iter()
        .map(|(t, _)| *t)
        .filter(|t| (start..=end).contains(t))
        .collect();
    let seconds = (end - start) as f64 * 1e-9;
    assert!(seconds > 0.5, "the launch path took {seconds} s");
    let rate_hz = tf.len() as f64 / seconds;
    assert!(
        rate_hz >= 50.0,
        "/tf at {rate_hz:.1} Hz during the launch path"
    );
    // One pause: the arm stands still on the path for the last look's
    // frame (one frame period of the camera, 33 ms at 30 Hz); otherwise no
    // gap wider than 20 ms.
    let mut gaps_ms: Vec<f64> = tf.windows(2).map(|w| (w[1] - w[0]) as f64 * 1e-6).collect();
    gaps_ms.sort_by(|a, b| b.total_cmp(a));
    assert!(gaps_ms[0] <= 50.0, "a {} ms gap in /tf", gaps_ms[0]);
    assert!(
        gaps_ms[1] <= 20.0,
        "a second gap in /tf, of {} ms",
        gaps_ms[1]
    );

    // The same seed, the same recording: the same messages on every topic
    // with the same times and bytes.
    let second = decode(&b.join(MCAP_FILE));
    assert_eq!(
        first.keys().collect::<Vec<_>>(),
        second.keys().collect::<Vec<_>>()
    );
    for (topic, messages) in &first {
        let other = &second[topic];
        assert_eq!(messages.len(), other.len(), "{topic}: message counts");
        if let Some(i) = (0..messages.len()).find(|&i| messages[i] != other[i]) {
            panic!("{topic}: message {i} differs between two runs of seed 1");
        }
    }
}

#[tokio::test(start_paused = true)]
async fn a_recording_that_cannot_be_written_loses_only_itself() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    // run.mcap cannot be created: a directory holds its name.
    std::fs::create_dir_all(out.join(MCAP_FILE)).unwrap();
    lab_run(&out, 2).await;
    for f in ["events.jsonl", "map.bt", "plan.json", "scout.h264"] {
        let len = std::fs::metadata(out.join(f)).map_or(0, |m| m.len());
        assert!(len > 0, "{f} is missing or empty");
    }
    let summary: Value =
        serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["outcome"], "completed", "{summary}");
    let error = summary["recording"]["error"].as_str().unwrap();
    assert!(error.contains(MCAP_FILE), "{error}");
}
