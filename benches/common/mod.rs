//! What the benches that measure under load share: the lab mock-up's
//! launch problem, and the launch search keeping both cores busy at the
//! lowest priority, as the supervisor runs its computations (`compute`).

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use mavlaunch::config::{self, Carrier, Mission};
use mavlaunch::launch::{LaunchSetup, find_launch};
use mavlaunch::map::OccupancyMap;
use mavlaunch::supervisor::context::lower_current_thread_priority;

/// The built-in carrier, the lab mock-up's mission and scene, the scene's
/// map at the mission's voxel size, and the nominal launch setup in it.
/// Each bench takes the parts it needs, so some go unread in some.
#[allow(dead_code)]
pub struct LabLaunch {
    pub carrier: Carrier,
    pub mission: Mission,
    pub scene: mavlaunch_hal::Scene,
    pub map: OccupancyMap,
    pub setup: Arc<LaunchSetup>,
}

pub fn lab_launch() -> LabLaunch {
    let carrier = Carrier::builtin();
    let mission = config::load_mission("missions/lab-mockup.toml").expect("mission");
    let scene = config::load_scene("missions/scenes/lab-mockup.toml").expect("scene");
    let map = OccupancyMap::from_scene(&scene, mission.launch.voxel_m).expect("map");
    let setup = Arc::new(LaunchSetup::nominal(&carrier, &mission, &map, None).expect("setup"));
    LabLaunch {
        carrier,
        mission,
        scene,
        map,
        setup,
    }
}

/// Two threads, one per core, each searching `setup`'s launch again and
/// again at the lowest priority until `stop` is raised; each ends with
/// the number of searches it ran.
pub fn search_on_both_cores(
    setup: &Arc<LaunchSetup>,
    stop: &Arc<AtomicBool>,
) -> Vec<std::thread::JoinHandle<u64>> {
    (0..2)
        .map(|_| {
            let (setup, stop) = (setup.clone(), stop.clone());
            std::thread::spawn(move || {
                lower_current_thread_priority();
                let mut searches = 0u64;
                while !stop.load(Ordering::Relaxed) {
                    let _ = find_launch(&setup.problem(), Some(&stop));
                    searches += 1;
                }
                searches
            })
        })
        .collect()
}

/// A multi-threaded runtime with two workers, one per core.
pub fn two_worker_runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("runtime")
}
