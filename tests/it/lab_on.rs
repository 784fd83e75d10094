//! The lab mission (seed 7) on a carrier's devices as `devices::start`
//! makes them, for the real drivers' whole-mission tests: the in-process
//! simulator they name must be running, and an abort can be sent in a
//! state once the simulated world shows a condition.

use std::sync::Arc;
use std::time::Duration;

use mavlaunch::config::{self, Carrier};
use mavlaunch::devices::{self, CarrierDevices, Simulators};
use mavlaunch::supervisor::context::{Ctx, Status};
use mavlaunch::supervisor::events::Recorder;
use mavlaunch::supervisor::{Outcome, StateId, run_mission};
use mavlaunch_hal::Pose;
use mavlaunch_hal::sim::{SimHandles, SimWorld};

/// An abort to send: in `state`, once `when` holds of the world.
pub struct AbortIn {
    pub state: StateId,
    pub when: fn(&SimWorld) -> bool,
}

impl AbortIn {
    /// As soon as the mission enters `state`.
    pub fn entering(state: StateId) -> Self {
        Self {
            state,
            when: |_| true,
        }
    }
}

/// A mission run to its end, its devices and simulators still up.
pub struct LabRun {
    pub outcome: Outcome,
    pub sim: SimHandles,
    pub simulators: Simulators,
    ctx: Ctx,
}

impl LabRun {
    /// Drops the devices, then stops the simulators: the outcome.
    pub async fn finish(self) -> Outcome {
        drop(self.ctx);
        self.simulators.shutdown().await;
        self.outcome
    }
}

/// `carrier`'s devices in the lab mock-up's scene, the simulators seeded
/// with 7.
pub async fn lab_devices(carrier: &Carrier) -> CarrierDevices {
    let scene = config::load_scene("missions/scenes/lab-mockup.toml").unwrap();
    devices::start(carrier, scene, Pose::identity(), 7)
        .await
        .unwrap()
}

/// Runs the lab mission on `carrier`, whose devices include the
/// in-process simulator named `simulator` (as `Simulators` names it),
/// its gates confirming themselves.
pub async fn lab_mission(carrier: Carrier, simulator: &str, abort: Option<AbortIn>) -> LabRun {
    let mission = config::load_mission("missions/lab-mockup.toml").unwrap();
    let CarrierDevices {
        devices,
        sim,
        simulators,
    } = lab_devices(&carrier).await;
    assert!(
        simulators.servers.iter().any(|s| s.what == simulator),
        "the {simulator} simulator runs in-process"
    );
    let (_control_tx, control_rx) = tokio::sync::mpsc::unbounded_channel();
    let (abort_tx, abort_rx) = tokio::sync::mpsc::unbounded_channel();
    let (ctx, status) = Ctx::new(
        devices,
        Arc::new(carrier),
        Arc::new(mission),
        Recorder::in_memory(),
        control_rx,
        7,
    );
    let mut ctx = ctx.confirming_itself();
    let aborter = abort.map(|AbortIn { state, when }| {
        let mut status = status.clone();
        let world = sim.world();
        tokio::spawn(async move {
            if status.wait_for(|s: &Status| s.state == state).await.is_ok() {
                while !when(&world) {
                    tokio::time::sleep(Duration::from_millis(20)).await;
                }
                let _ = abort_tx.send(format!("test abort in {state}"));
            }
            let _ = status.wait_for(|s| s.state.is_terminal()).await;
        })
    });
    let outcome = run_mission(&mut ctx, abort_rx).await;
    if let Some(a) = aborter {
        a.abort();
    }
    LabRun {
        outcome,
        sim,
        simulators,
        ctx,
    }
}
