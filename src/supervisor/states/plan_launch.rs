//! PlanLaunch: the pick-up's configurations at the dock, then Algorithm 1
//! in the map just built, both at the site where the base stopped.

use std::sync::Arc;

use serde_json::json;

use super::{Aborted, PickUp, PlanLaunchNext, Reposition};
use crate::launch::{LaunchError, LaunchPlan, LaunchSetup, search};
use crate::map::OccupancyMap;
use crate::site::{DockPlate, MapCoverage, Site, Tool};
use crate::supervisor::abort::AbortCause;
use crate::supervisor::context::{Ctx, Fault};
use crate::supervisor::motion::{self, MotionError, PickUpJoints, rest_joints};
use crate::supervisor::products::{LaunchProducts, Product};

use super::reconstruct::MappingReport;

/// Algorithm 1 in the map just built.
#[derive(Debug)]
pub struct PlanLaunch {
    pub site: Site,
    pub map: Arc<OccupancyMap>,
    pub mapping: MappingReport,
}

/// The launch chosen and the pick-up that precedes it.
#[derive(Debug, Clone)]
pub struct LaunchChoice {
    pub site: Site,
    pub setup: LaunchSetup,
    pub plan: LaunchPlan,
    pub pick_up: PickUpJoints,
}

impl PlanLaunch {
    /// The way on when nothing is feasible from where the base stands:
    /// a reposition, while the mission allows more (`None` otherwise).
    fn reposition(&self, ctx: &mut Ctx, why: &str) -> Option<PlanLaunchNext> {
        let done = ctx.repositions.len();
        let allowed = usize::try_from(ctx.mission.navigate.reposition_attempts).unwrap_or(0);
        if done >= allowed {
            return None;
        }
        ctx.note(
            format!(
                "nothing feasible from where the base stands ({why}): reposition {} of at most {allowed}",
                done + 1
            ),
            json!({ "reason": why }),
        );
        Some(PlanLaunchNext::Reposition(Reposition {
            site: self.site.clone(),
            map: self.map.clone(),
            reason: why.to_owned(),
        }))
    }

    pub async fn run(self, ctx: &mut Ctx) -> Result<PlanLaunchNext, Fault> {
        let rest = rest_joints(ctx);
        // The pick-up's checkers and joints, off the runtime; the site's
        // obstacle grid is built once for every checker of this state.
        let (site, map) = (self.site.clone(), self.map.clone());
        let found = ctx
            .compute("plan the pick-up", move |_| {
                let env = site
                    .environment(&map, MapCoverage::LaunchRegion)
                    .map_err(|e| MotionError::Model(e.to_string()))?;
                let build = |tool, plate| {
                    site.checker(env.clone(), tool, plate)
                        .map_err(|e| MotionError::Model(e.to_string()))
                };
                let open_plate = build(Tool::OpenEmpty, DockPlate::Included)?;
                let open_free = build(Tool::OpenEmpty, DockPlate::Excluded)?;
                let closed_free = build(Tool::ClosedWithMav, DockPlate::Excluded)?;
                motion::pick_up_joints(&site, &open_plate, &open_free, &closed_free, &rest)
                    .map(|joints| (joints, env))
            })
            .await?;
        let (pick_up, env) = match found {
            Ok(found) => found,
            Err(e @ (MotionError::Unreachable(_) | MotionError::Blocked(_))) => {
                let why = format!("plan the pick-up: {e}");
                if let Some(next) = self.reposition(ctx, &why) {
                    return Ok(next);
                }
                return Err(ctx.fail(
                    AbortCause::NoFeasibleLaunch,
                    "plan the pick-up",
                    e.to_string(),
                ));
            }
            Err(e) => {
                return Err(ctx.fail(AbortCause::Internal, "plan the pick-up", e.to_string()));
            }
        };
        ctx.recovery.pick_up = Some(pick_up);

        let site = self.site.clone();
        let seed = ctx.seed;
        let explain = ctx.products.keeps();
        let searched = ctx
            .compute("search for a launch", move |cancel| {
                let t = std::time::Instant::now();
                let mut setup = LaunchSetup::in_environment(&site, env, Some(pick_up.lift))?;
                setup.planner.rrt.seed = seed;
                let setup_s = t.elapsed().as_secs_f64();
                // With the whole region classified for the figure when the
                // run keeps it: the search's verdicts on what it examined,
                // checks 1–3 beyond.
                let searched = search(&setup.problem(), explain, Some(cancel));
                let search_s = t.elapsed().as_secs_f64() - setup_s;
                Ok::<_, crate::launch::LaunchSetupError>((setup, searched, setup_s, search_s))
            })
            .await?;
        let (setup, searched, setup_s, search_s) = searched.map_err(|e| {
            ctx.error_fault(AbortCause::NoFeasibleLaunch, "set up the launch search", &e)
        })?;
        let crate::launch::Search {
            found,
            classified,
            path_checked,
            planner,
        } = searched;
        let (launch, rejected, examined) = match &found {
            Ok(plan) => (Some(plan.clone()), plan.rejected, plan.examined),
            Err(LaunchError::NoFeasibleLaunch { examined, rejected })
            | Err(LaunchError::Cancelled { examined, rejected }) => (None, *rejected, *examined),
        };
        ctx.products.put(Product::Map(self.map.clone()));
        if explain {
            let (m, c) = (&ctx.mission.name, &ctx.carrier.name);
            ctx.products.put(Product::Launch(Box::new(LaunchProducts {
                title: format!("Launch region of mission “{m}” (carrier “{c}”), as mapped"),
                setup: setup.clone(),
                map: self.map.clone(),
                plan: launch,
                rejected,
                examined,
                classified,
                path_checked: path_checked.clone(),
                extra: json!({ "mission": m, "carrier": c, "map": "map.bt" }),
            })));
        }
        tracing::debug!(setup_s, search_s, "the launch search's parts");
        let check4 = json!({
            "path_checked": path_checked.len(),
            "joined_unreached": planner.known_unreachable,
            "queries": planner.queries,
            "start_tree_nodes": planner.start_tree_nodes,
        });
        match found {
            Ok(plan) => {
                let c = &plan.candidate;
                let t = c.world_from_mav.translation.vector;
                ctx.note(
                    format!(
                        "launch at ({:.3}, {:.3}, {:.3}) m, yaw {:.0}°",
                        t.x,
                        t.y,
                        t.z,
                        c.yaw_rad.to_degrees()
                    ),
                    json!({
                        "examined": plan.examined,
                        "distance_from_l0_m": c.distance_m,
                        "predicted_dip_m": setup.takeoff.dip_m,
                        "check4": check4,
                    }),
                );
                Ok(PlanLaunchNext::PickUp(PickUp {
                    choice: LaunchChoice {
                        site: self.site,
                        setup,
                        plan,
                        pick_up,
                    },
                    map: self.map,
                }))
            }
            Err(LaunchError::NoFeasibleLaunch { examined, rejected }) => {
                let message =
                    format!("no feasible launch among {examined} candidates ({rejected})");
                if let Some(next) = self.reposition(ctx, &message) {
                    return Ok(next);
                }
                let message = match ctx.repositions.len() {
                    0 => message,
                    n => format!("{message}, after {n} repositions"),
                };
                let fault = ctx.fail(AbortCause::NoFeasibleLaunch, "search for a launch", message);
                Ok(PlanLaunchNext::Aborted(Aborted { fault }))
            }
            Err(e @ LaunchError::Cancelled { .. }) => {
                Err(ctx.fail(AbortCause::Operator, "search for a launch", e.to_string()))
            }
        }
    }
}
