//! `docs/foxglove-layout.json` against a recorded run: valid JSON in
//! Foxglove's layout form (every panel placed, every placed panel
//! configured), and every topic, schema, frame and message field it names
//! present in the `run.mcap` of a lab mission recorded on paused time.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

use serde_json::Value;

use mavlaunch::recording::{FRAME_WORLD, MCAP_FILE};

const LAYOUT: &str = "docs/foxglove-layout.json";

/// What a recording holds that a layout can name.
struct Recorded {
    /// Topic → schema name.
    schemas: BTreeMap<String, String>,
    /// Every frame of `/tf`, parent or child.
    frames: BTreeSet<String>,
    /// The JSON messages of `/state`.
    state: Vec<Value>,
}

/// One field of a protobuf message: its number and, for length-delimited
/// fields, its bytes.
fn proto_fields(mut buf: &[u8]) -> Vec<(u64, Option<&[u8]>)> {
    fn varint(buf: &mut &[u8]) -> u64 {
        let mut v = 0u64;
        for shift in (0..64).step_by(7) {
            let (b, rest) = buf.split_first().expect("a truncated varint");
            *buf = rest;
            v |= u64::from(b & 0x7f) << shift;
            if b & 0x80 == 0 {
                return v;
            }
        }
        panic!("a varint longer than 10 bytes");
    }
    let mut out = Vec::new();
    while !buf.is_empty() {
        let key = varint(&mut buf);
        let value = match key & 7 {
            0 => {
                varint(&mut buf);
                None
            }
            1 => {
                buf = &buf[8..];
                None
            }
            2 => {
                let len = usize::try_from(varint(&mut buf)).unwrap();
                let (v, rest) = buf.split_at(len);
                buf = rest;
                Some(v)
            }
            5 => {
                buf = &buf[4..];
                None
            }
            wire => panic!("protobuf wire type {wire}"),
        };
        out.push((key >> 3, value));
    }
    out
}

/// The frames of one `foxglove.FrameTransforms` message: field 1 holds
/// each `FrameTransform`, whose fields 2 and 3 are the parent and child.
fn tf_frames(message: &[u8]) -> Vec<String> {
    let mut frames = Vec::new();
    for (field, transform) in proto_fields(message) {
        let Some(transform) = transform.filter(|_| field == 1) else {
            continue;
        };
        for (f, v) in proto_fields(transform) {
            if let (2 | 3, Some(name)) = (f, v) {
                frames.push(String::from_utf8(name.to_vec()).unwrap());
            }
        }
    }
    frames
}

fn recorded(path: &Path) -> Recorded {
    let bytes = std::fs::read(path).unwrap();
    let mut r = Recorded {
        schemas: BTreeMap::new(),
        frames: BTreeSet::new(),
        state: Vec::new(),
    };
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let topic = m.channel.topic.clone();
        let schema = m.channel.schema.as_ref().map_or("", |s| s.name.as_str());
        r.schemas.insert(topic.clone(), schema.to_owned());
        match topic.as_str() {
            "/tf" => r.frames.extend(tf_frames(&m.data)),
            "/state" => r.state.push(serde_json::from_slice(&m.data).unwrap()),
            _ => {}
        }
    }
    r
}

/// Every string in `v`, keys of objects included.
fn strings(v: &Value, out: &mut Vec<String>) {
    match v {
        Value::String(s) => out.push(s.clone()),
        Value::Array(a) => a.iter().for_each(|x| strings(x, out)),
        Value::Object(o) => {
            for (k, x) in o {
                out.push(k.clone());
                strings(x, out);
            }
        }
        _ => {}
    }
}

/// The topic of a message path (`/state.custody` → `/state`).
fn topic_of(path: &str) -> &str {
    path.split(['.', '{', '[']).next().unwrap_or(path)
}

/// The panel ids at the leaves of the layout tree.
fn placed(tree: &Value, out: &mut Vec<String>) {
    match tree {
        Value::String(id) => out.push(id.clone()),
        Value::Object(split) => {
            for side in ["first", "second"] {
                let child = split
                    .get(side)
                    .unwrap_or_else(|| panic!("a split without `{side}`: {tree}"));
                placed(child, out);
            }
            let dir = split.get("direction").and_then(Value::as_str);
            assert!(matches!(dir, Some("row" | "column")), "{tree}");
        }
        other => panic!("not a layout node: {other}"),
    }
}

/// The one panel of a kind (`3D`, `Image`, ...): its id is `KIND!name`.
fn panel<'a>(config: &'a serde_json::Map<String, Value>, kind: &str) -> &'a Value {
    let mut found = config
        .iter()
        .filter(|(id, _)| id.split('!').next() == Some(kind));
    let (_, p) = found
        .next()
        .unwrap_or_else(|| panic!("no {kind} panel in the layout"));
    assert!(found.next().is_none(), "more than one {kind} panel");
    p
}

#[tokio::test(start_paused = true)]
async fn the_foxglove_layout_names_only_what_a_run_records() {
    let layout: Value = serde_json::from_str(&std::fs::read_to_string(LAYOUT).unwrap())
        .unwrap_or_else(|e| panic!("{LAYOUT} is not JSON: {e}"));
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    super::recording::lab_run(&run, 1).await;
    let rec = recorded(&run.join(MCAP_FILE));

    // Every configured panel is placed, and every placed one configured.
    let config = layout["configById"].as_object().expect("configById");
    let mut leaves = Vec::new();
    placed(&layout["layout"], &mut leaves);
    leaves.sort();
    let mut ids: Vec<String> = config.keys().cloned().collect();
    ids.sort();
    assert_eq!(leaves, ids, "placed panels against configured ones");

    // Every topic the layout names (a string or key starting with `/`,
    // message paths cut at their first field) is one the run recorded.
    let mut all = Vec::new();
    strings(&layout, &mut all);
    let named: BTreeSet<&str> = all
        .iter()
        .filter(|s| s.starts_with('/'))
        .map(|s| topic_of(s))
        .collect();
    let missing: Vec<&&str> = named
        .iter()
        .filter(|t| !rec.schemas.contains_key(**t))
        .collect();
    assert!(
        missing.is_empty(),
        "the layout names topics run.mcap lacks: {missing:?} (it has {:?})",
        rec.schemas.keys().collect::<Vec<_>>()
    );

    // The 3-D panel: in the world frame, frames named are /tf's, and the
    // map and launch topics (all of them) shown.
    let three_d = panel(config, "3D");
    assert_eq!(three_d["followTf"], FRAME_WORLD);
    let mut frames: Vec<&str> = vec![three_d["followTf"].as_str().unwrap()];
    for key in three_d["transforms"].as_object().unwrap().keys() {
        frames.push(key.strip_prefix("frame:").expect("a frame:NAME key"));
    }
    for layer in three_d["layers"].as_object().unwrap().values() {
        if let Some(f) = layer["frameId"].as_str() {
            frames.push(f);
        }
    }
    for f in frames {
        assert!(
            rec.frames.contains(f),
            "the 3-D panel names the frame {f:?}; /tf has {:?}",
            rec.frames
        );
    }
    for topic in rec
        .schemas
        .keys()
        .filter(|t| t.starts_with("/map/") || t.starts_with("/launch/"))
    {
        assert_eq!(
            three_d["topics"][topic.as_str()]["visible"],
            true,
            "{topic} is not shown in the 3-D panel"
        );
    }

    // The video, the log and the state, on topics of the schemas their
    // panels read.
    let video = panel(config, "Image")["imageMode"]["imageTopic"]
        .as_str()
        .unwrap();
    assert_eq!(rec.schemas[video], "foxglove.CompressedVideo", "{video}");
    let log = panel(config, "RosOut")["topicToRender"].as_str().unwrap();
    assert_eq!(rec.schemas[log], "foxglove.Log", "{log}");
    assert_eq!(panel(config, "RawMessages")["topicPath"], "/state");
    // The state timeline's paths name fields every /state message has.
    assert!(!rec.state.is_empty(), "no /state messages");
    let paths = panel(config, "StateTransitions")["paths"]
        .as_array()
        .unwrap();
    assert!(!paths.is_empty());
    for p in paths {
        let path = p["value"].as_str().unwrap();
        let (topic, field) = path.split_once('.').expect("TOPIC.FIELD");
        assert_eq!(topic, "/state", "{path}");
        for m in &rec.state {
            assert!(m[field].is_string(), "{path}: not in {m}");
        }
    }
    // Not vacuous: the layout names the topics of each kind of panel.
    for t in [
        "/map/occupied",
        "/launch/choice",
        "/scout/video",
        "/events",
        "/state",
    ] {
        assert!(named.contains(t), "the layout does not name {t}");
    }
}
