//! `mavlaunch plan`: the lab mock-up gives a launch off L0 inside the
//! search region with all three files written; the same world as a `.bt`
//! map gives the same launch; a launch region filled by a box exits 3 with
//! the counts; a missing scene exits 2.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use serde_json::Value;

const BIN: &str = env!("CARGO_BIN_EXE_mavlaunch");
const MISSION: &str = "missions/lab-mockup.toml";
const SCENE: &str = "missions/scenes/lab-mockup.toml";
/// L0 of the lab mock-up in the world (the base at x = 2 m, facing +x).
const L0: [f64; 3] = [2.65, 0.0, 0.5];
/// The mission's search box, half extents along the base (= world) axes.
const HALF: [f64; 3] = [0.30, 0.15, 0.20];

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn plan(args: &[&str], out: &Path) -> Output {
    Command::new(BIN)
        .arg("plan")
        .args(args)
        .arg("--out")
        .arg(out)
        .current_dir(root())
        .output()
        .unwrap()
}

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

fn read_json(path: &Path) -> Value {
    serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap()
}

fn xyz(v: &Value) -> [f64; 3] {
    let a = v.as_array().unwrap();
    [0, 1, 2].map(|i| a[i].as_f64().unwrap())
}

#[test]
fn the_lab_mockup_plans_a_launch_off_l0_inside_the_region() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let run = plan(&[MISSION, "--scene", SCENE], &out);
    assert_eq!(run.status.code(), Some(0), "{}", text(&run.stderr));
    for f in ["plan.json", "launch-region.png", "launch-region.json"] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    let png = std::fs::read(out.join("launch-region.png")).unwrap();
    assert_eq!(&png[1..4], b"PNG");

    let doc = read_json(&out.join("plan.json"));
    assert_eq!(doc["found"], true);
    let p = xyz(&doc["launch"]["xyz_m"]);
    let off: Vec<f64> = (0..3).map(|i| p[i] - L0[i]).collect();
    assert!(
        off.iter().map(|d| d * d).sum::<f64>().sqrt() > 1e-6,
        "the pocket makes L0 itself unsafe, got {p:?}"
    );
    for i in 0..3 {
        assert!(off[i].abs() <= HALF[i] + 1e-9, "axis {i}: {p:?}");
    }
    assert!(doc["launch"]["yaw_deg"].is_number());
    // The matrix holds the same position, and is a level pose.
    let m = doc["launch"]["world_from_mav"].as_array().unwrap();
    for i in 0..3 {
        assert!((m[i][3].as_f64().unwrap() - p[i]).abs() < 1e-12);
    }
    assert!((m[2][2].as_f64().unwrap() - 1.0).abs() < 1e-12);
    // The trajectory at 500 Hz, ending where the waypoints end.
    let t = &doc["trajectory"];
    assert!((t["sample_period_s"].as_f64().unwrap() - 0.002).abs() < 1e-12);
    let positions = t["positions_rad"].as_array().unwrap();
    let waypoints = t["waypoints_rad"].as_array().unwrap();
    assert!(positions.len() > 1 && waypoints.len() >= 2);
    assert_eq!(positions.last(), waypoints.last());
    assert!(doc["takeoff"]["dip_m"].as_f64().unwrap() > 0.0);
    let examined = doc["examined"].as_u64().unwrap();
    let r = &doc["rejected"];
    let rejected: u64 = [
        "blocked",
        "takeoff_unsafe",
        "unreachable",
        "held_collides",
        "path_infeasible",
    ]
    .iter()
    .map(|k| r[k].as_u64().unwrap())
    .sum();
    assert_eq!(rejected + 1, examined);
    for k in ["search_ms", "classification_ms"] {
        assert!(doc["timings"][k].as_f64().unwrap() >= 0.0);
    }

    // The region file: every candidate, classified; the winner is valid.
    let region = read_json(&out.join("launch-region.json"));
    let candidates = region["candidates"].as_array().unwrap();
    assert_eq!(
        candidates.len() as u64,
        doc["region"]["candidates"].as_u64().unwrap()
    );
    assert!(candidates.iter().any(|c| c["class"] == "valid"));
    let stdout = text(&run.stdout);
    assert!(stdout.contains("launch:"), "{stdout}");
}

#[test]
fn the_same_world_as_a_bt_map_gives_the_same_launch() {
    use mavlaunch::map::{OccupancyMap, write_bt};
    let dir = tempfile::tempdir().unwrap();
    let scene = mavlaunch::config::load_scene(root().join(SCENE)).unwrap();
    let map = OccupancyMap::from_scene(&scene, 0.05).unwrap();
    let bt = dir.path().join("lab.bt");
    let mut bytes = Vec::new();
    write_bt(&map, &mut bytes).unwrap();
    std::fs::write(&bt, bytes).unwrap();

    let from_map = plan(
        &[
            MISSION,
            "--map",
            bt.to_str().unwrap(),
            "--no-figure",
            "--json",
        ],
        &dir.path().join("map"),
    );
    assert_eq!(
        from_map.status.code(),
        Some(0),
        "{}",
        text(&from_map.stderr)
    );
    let summary: Value = serde_json::from_slice(&from_map.stdout).unwrap();
    assert!(!dir.path().join("map/launch-region.png").exists());
    let from_scene = plan(&[MISSION, "--scene", SCENE], &dir.path().join("scene"));
    assert_eq!(from_scene.status.code(), Some(0));
    let doc = read_json(&dir.path().join("scene/plan.json"));
    assert_eq!(summary["launch"]["lattice"], doc["launch"]["lattice"]);
    assert_eq!(summary["launch"]["yaw_deg"], doc["launch"]["yaw_deg"]);
}

#[test]
fn a_launch_region_filled_by_a_box_exits_3_with_the_counts() {
    let dir = tempfile::tempdir().unwrap();
    // A box over the search region, short of it by less than the MAV's
    // half size on every side: every candidate's body meets one of its
    // voxels, while the arm at rest behind it stays free.
    let mut scene = std::fs::read_to_string(root().join(SCENE)).unwrap();
    scene.push_str(
        "\n[[boxes]]\nname = \"fills the launch region\"\n\
         center_m = [2.65, 0.0, 0.5]\nsize_m = [0.58, 0.28, 0.36]\n",
    );
    let scene_path = dir.path().join("full.toml");
    std::fs::write(&scene_path, scene).unwrap();
    let out = dir.path().join("run");
    let run = plan(&[MISSION, "--scene", scene_path.to_str().unwrap()], &out);
    let stdout = text(&run.stdout);
    assert_eq!(run.status.code(), Some(3), "{stdout}{}", text(&run.stderr));
    assert!(stdout.contains("no feasible launch among"), "{stdout}");
    assert!(stdout.contains(" blocked"), "{stdout}");
    let doc = read_json(&out.join("plan.json"));
    assert_eq!(doc["found"], false);
    assert!(doc["launch"].is_null());
    let examined = doc["examined"].as_u64().unwrap();
    assert!(examined > 0);
    assert_eq!(doc["rejected"]["blocked"].as_u64(), Some(examined));
    // The figure shows why.
    assert!(out.join("launch-region.png").is_file());
}

#[test]
fn a_missing_scene_is_bad_input() {
    let dir = tempfile::tempdir().unwrap();
    let run = plan(
        &[MISSION, "--scene", "missions/scenes/no-such-scene.toml"],
        &dir.path().join("run"),
    );
    assert_eq!(run.status.code(), Some(2));
    let stderr = text(&run.stderr);
    assert!(stderr.contains("no-such-scene.toml"), "{stderr}");
    assert!(!dir.path().join("run/plan.json").exists());
}

#[test]
fn an_invalid_mission_is_bad_input_with_its_location() {
    let dir = tempfile::tempdir().unwrap();
    let text_in = std::fs::read_to_string(root().join(MISSION))
        .unwrap()
        .replace("voxel_m = 0.05", "voxel_m = 2.0");
    let mission = dir.path().join("m.toml");
    std::fs::write(&mission, text_in).unwrap();
    let run = plan(
        &[mission.to_str().unwrap(), "--scene", SCENE],
        &dir.path().join("run"),
    );
    assert_eq!(run.status.code(), Some(2));
    let stderr = text(&run.stderr);
    assert!(
        stderr.contains("m.toml:") && stderr.contains("launch.voxel_m"),
        "{stderr}"
    );
}

#[test]
fn the_planning_benchmark_moved_to_bench_planning() {
    let run = Command::new(BIN)
        .args(["bench", "planning", "--queries", "2", "--json"])
        .current_dir(root())
        .output()
        .unwrap();
    let report: Value = serde_json::from_slice(&run.stdout).unwrap();
    assert_eq!(report["queries"], 2);
}
