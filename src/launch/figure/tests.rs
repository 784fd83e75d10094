use super::*;
use nalgebra::{Translation3, UnitQuaternion};

fn candidate(lattice: [i32; 3], yaw_rad: f64) -> Candidate {
    let p = Vector3::new(1.0, 0.0, 0.5) + Vector3::from(lattice.map(f64::from)) * 0.05;
    Candidate {
        lattice,
        distance_m: (Vector3::from(lattice.map(f64::from)) * 0.05).norm(),
        yaw_rad,
        world_from_mav: Pose::from_parts(
            Translation3::from(p),
            UnitQuaternion::from_euler_angles(0.0, 0.0, yaw_rad),
        ),
    }
}

fn region() -> Vec<Classified> {
    let mut out = Vec::new();
    for k in -2..=2 {
        for j in -2..=2 {
            for i in -3..=3 {
                for (n, yaw) in [0.0, std::f64::consts::FRAC_PI_2].into_iter().enumerate() {
                    let class = match (i + j + k + n as i32).rem_euclid(5) {
                        0 => CandidateClass::Valid,
                        1 => CandidateClass::Blocked,
                        2 => CandidateClass::TakeoffUnsafe,
                        3 => CandidateClass::Unreachable,
                        _ => CandidateClass::PathInfeasible,
                    };
                    out.push(Classified {
                        candidate: candidate([i, j, k], yaw),
                        class,
                    });
                }
            }
        }
    }
    out
}

#[test]
fn the_best_class_over_yaws_wins_per_cell() {
    let r = region();
    let best = best_per_cell(&r, TOP, false);
    assert_eq!(best.len(), 7 * 5);
    // Cell (0, 0): yaw 0 is valid (0 mod 5).
    assert_eq!(best[&(0, 0)], CandidateClass::Valid);
    // Cell (1, 0): classes 1 (blocked) and 2 (takeoff-unsafe).
    assert_eq!(best[&(1, 0)], CandidateClass::TakeoffUnsafe);
    let side = best_per_cell(&r, SIDE, false);
    assert_eq!(side.len(), 7 * 5);
    // Over the whole column every cell has a valid yaw somewhere.
    let column = best_per_cell(&r, TOP, true);
    assert!(column.values().all(|&c| c == CandidateClass::Valid));
}

#[test]
fn a_figure_and_its_json_are_written() {
    let dir = tempfile::tempdir().unwrap();
    let r = region();
    let view = RegionView {
        title: "test region".into(),
        world_from_lattice: Pose::from_parts(
            Translation3::new(1.0, 0.0, 0.5),
            UnitQuaternion::identity(),
        ),
        voxel_m: 0.05,
        map_voxel_m: 0.05,
        examined: 40,
    };
    let occupied = (0..10).map(|i| Point3::new(1.0 + 0.05 * f64::from(i), 0.1, 0.5));
    let png = dir.path().join("region.png");
    write_region_png(&png, &r, &view, occupied, Some(&r[0].candidate)).unwrap();
    let bytes = std::fs::read(&png).unwrap();
    assert_eq!(&bytes[1..4], b"PNG");
    let json_path = dir.path().join("region.json");
    write_region_json(&json_path, &r).unwrap();
    let doc: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&json_path).unwrap()).unwrap();
    assert_eq!(doc["candidates"].as_array().unwrap().len(), r.len());
    assert_eq!(doc["candidates"][0]["class"], class_name(r[0].class));
    assert_eq!(doc["candidates"][0]["lattice"], json!([-3, -2, -2]));
    let valid = r
        .iter()
        .filter(|c| c.class == CandidateClass::Valid)
        .count();
    assert_eq!(doc["counts"]["valid"], valid);
}

#[test]
fn an_unwritable_path_is_an_error_not_a_panic() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("no/such/dir/region.png");
    let view = RegionView {
        title: "t".into(),
        world_from_lattice: Pose::identity(),
        voxel_m: 0.05,
        map_voxel_m: 0.05,
        examined: 40,
    };
    assert!(write_region_png(&missing, &region(), &view, [], None).is_err());
    assert!(write_region_json(&missing.with_extension("json"), &region()).is_err());
}
