//! Algorithm 1 on the lab mock-up: the time to the first valid launch (the
//! planner's seed 1, and seeds 1 to 12 in turn), the
//! classification of a 1 m cube at 5 cm (checks 1-3), and the rate of the
//! cheap prune (checks 1-2: MAV body and takeoff sweep against the map and
//! the carrier).
//!
//! Run: `cargo bench --bench launch`.

#![allow(clippy::expect_used)]

use std::hint::black_box;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use nalgebra::Vector3;

use mavlaunch::config::{self, Carrier, SearchRegion};
use mavlaunch::launch::{LaunchProblem, LaunchSetup, candidates, classify, find_launch, prune};
use mavlaunch::map::OccupancyMap;

fn bench(c: &mut Criterion) {
    let carrier = Carrier::builtin();
    let mission = config::load_mission("missions/lab-mockup.toml").expect("mission");
    let scene = config::load_scene("missions/scenes/lab-mockup.toml").expect("scene");
    let map = OccupancyMap::from_scene(&scene, mission.launch.voxel_m).expect("map");
    let setup = LaunchSetup::nominal(&carrier, &mission, &map, None).expect("setup");
    let problem = setup.problem();
    assert!(
        find_launch(&problem, None).is_ok(),
        "the lab mock-up has a launch"
    );
    let cube = LaunchProblem {
        search: SearchRegion::Box {
            half_extents_m: Vector3::repeat(0.5),
        },
        ..problem
    };
    let cube_candidates = candidates(&cube);
    eprintln!("1 m cube: {} candidates", cube_candidates.len());

    let mut g = c.benchmark_group("launch");
    g.sample_size(20);
    g.bench_function("first_valid_launch_lab_mockup", |b| {
        b.iter(|| black_box(find_launch(&problem, None).map(|l| l.examined)))
    });
    // The planner's seed decides how quickly RRT-Connect finds the mouth of
    // the pocket: the first launch under each of twelve seeds, in turn
    // (one iteration is twelve searches; divide by 12).
    let planners: Vec<_> = (1..=12u64)
        .map(|seed| {
            let mut p = setup.planner.clone();
            p.rrt.seed = seed;
            p
        })
        .collect();
    g.bench_function("first_valid_launch_lab_mockup_seeds_1_to_12", |b| {
        b.iter(|| {
            for planner in &planners {
                let p = LaunchProblem { planner, ..problem };
                black_box(find_launch(&p, None).map(|l| l.examined).ok());
            }
        })
    });
    g.bench_function("classify_1m_cube_checks_1_to_3", |b| {
        b.iter(|| {
            for cand in &cube_candidates {
                black_box(classify(&cube, cand).0);
            }
        })
    });
    g.throughput(Throughput::Elements(cube_candidates.len() as u64));
    g.bench_function("prune_checks_1_2_1m_cube", |b| {
        b.iter(|| {
            for cand in &cube_candidates {
                black_box(prune(&cube, cand));
            }
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
