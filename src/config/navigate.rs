//! The mission's `[navigate]` table: how close to the site the base must
//! stop, and how the carrier moves itself when no launch is feasible from
//! where it stopped.

use serde::Deserialize;

use super::source::ConfigPath;
use super::validate::Checker;

/// How the base reaches the site, and the repositions.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NavigateConfig {
    /// A base that stops further than this from its goal is sent to it
    /// once more, metres.
    pub arrival_tolerance_m: f64,
    /// Or further off the goal's heading than this, radians.
    pub arrival_tolerance_rad: f64,
    /// When no launch is feasible from where the base stopped, base poses
    /// within this of the site are searched for one that offers one,
    /// metres.
    pub reposition_radius_m: f64,
    /// And within this of the site's heading, radians.
    pub reposition_radius_rad: f64,
    /// How many times the carrier may reposition before it aborts.
    pub reposition_attempts: u32,
}

impl Default for NavigateConfig {
    fn default() -> Self {
        NavigateConfig {
            arrival_tolerance_m: 0.10,
            arrival_tolerance_rad: 5f64.to_radians(),
            reposition_radius_m: 0.30,
            reposition_radius_rad: 15f64.to_radians(),
            reposition_attempts: 2,
        }
    }
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields, expecting = "a table")]
pub(crate) struct RawNavigate {
    arrival_tolerance_m: Option<f64>,
    arrival_tolerance_deg: Option<f64>,
    reposition_radius_m: Option<f64>,
    reposition_radius_deg: Option<f64>,
    reposition_attempts: Option<u64>,
}

pub(crate) fn navigate(ck: &mut Checker, at: &ConfigPath, raw: RawNavigate) -> NavigateConfig {
    let d = NavigateConfig::default();
    NavigateConfig {
        arrival_tolerance_m: raw.arrival_tolerance_m.map_or(d.arrival_tolerance_m, |v| {
            ck.positive_at_most(&at.key("arrival_tolerance_m"), v, 2.0)
        }),
        arrival_tolerance_rad: raw
            .arrival_tolerance_deg
            .map_or(d.arrival_tolerance_rad, |v| {
                ck.positive_at_most(&at.key("arrival_tolerance_deg"), v, 180.0)
                    .to_radians()
            }),
        reposition_radius_m: raw.reposition_radius_m.map_or(d.reposition_radius_m, |v| {
            ck.between(&at.key("reposition_radius_m"), v, 0.0, 2.0)
        }),
        reposition_radius_rad: raw
            .reposition_radius_deg
            .map_or(d.reposition_radius_rad, |v| {
                ck.between(&at.key("reposition_radius_deg"), v, 0.0, 90.0)
                    .to_radians()
            }),
        reposition_attempts: raw.reposition_attempts.map_or(d.reposition_attempts, |n| {
            ck.count_between(&at.key("reposition_attempts"), n, 0, 10) as u32
        }),
    }
}
