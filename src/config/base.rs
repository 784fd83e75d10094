//! The carrier file's `[base]` keys of the Nav2 backend
//! (`backend = "nav2"`): the ROS domain, the `NavigateToPose` action's
//! name, the goals' frame, the pose and odometry topics, when the base
//! counts as moving, and how patient to be, or that
//! `run` and the daemon start the simulated Nav2 in-process on loopback
//! (`endpoint = "in-process"`). Every key is optional.

use mavlaunch_hal::base::nav2::Nav2Config;
use mavlaunch_hal::ros2::{MAX_DOMAIN_ID, check_frame_id, check_ros_name};

use super::choices::BaseBackend;
use super::endpoint::{Endpoint, endpoint};
use super::source::ConfigPath;
use super::table::backend_table;
use super::validate::Checker;

/// The largest odometry noise a base may be still within: linear (m/s)
/// and angular (°/s).
const MAX_STILL_M_S: f64 = 0.5;
const MAX_STILL_DEG_S: f64 = 30.0;

/// The validated Nav2 settings.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Nav2Settings {
    /// The ROS 2 graph on the file's domain, or (`Endpoint::InProcess`)
    /// the simulated Nav2 (action server and pose topic over the simulated
    /// base) that `run` and the daemon start on loopback, on a domain of
    /// its own, with the driver pointed at it.
    pub endpoint: Endpoint,
    /// The driver's settings (`loopback_only` from `localhost_only`).
    pub driver: Nav2Config,
}

backend_table! {
    /// The `[base]` table, as read.
    struct RawBase {
        backend: String,
    }
    /// The `[base]` table's keys of the nav2 backend.
    keys RawNav2 by nav2_keys, first by any_set {
        endpoint: String,
        in_process_sim: bool,
        domain_id: u64,
        localhost_only: bool,
        action: String,
        frame_id: String,
        pose_topic: String,
        odom_topic: String,
        odom_max_age_secs: f64,
        moving_above_m_s: f64,
        moving_above_deg_s: f64,
        server_timeout_secs: f64,
        feedback_timeout_secs: f64,
        pose_max_age_secs: f64,
        cancel_timeout_secs: f64,
    }
}

fn ros_name(ck: &mut Checker, path: &ConfigPath, raw: Option<String>, default: &str) -> String {
    let Some(name) = raw else {
        return default.to_owned();
    };
    match check_ros_name(&name) {
        Ok(()) => name,
        Err(why) => {
            ck.invalid(path, format!("{name:?} is not a ROS 2 name: it {why}"));
            default.to_owned()
        }
    }
}

/// Validates the `[base]` table's Nav2 keys for `backend`.
pub(super) fn nav2(
    ck: &mut Checker,
    at: &ConfigPath,
    raw: RawNav2,
    backend: BaseBackend,
) -> Nav2Settings {
    let d = Nav2Settings::default();
    if backend == BaseBackend::Sim {
        if let Some(key) = raw.any_set() {
            ck.invalid(
                &at.key(key),
                "is for the nav2 backend; the sim backend is simulated already",
            );
        }
        return d;
    }
    let dd = &d.driver;
    let domain_id = raw.domain_id.map_or(dd.domain_id, |n| {
        ck.count_between(&at.key("domain_id"), n, 0, u64::from(MAX_DOMAIN_ID))
            .min(u64::from(MAX_DOMAIN_ID)) as u16
    });
    let frame_id = match raw.frame_id {
        None => dd.frame_id.clone(),
        Some(frame) => match check_frame_id(&frame) {
            Ok(()) => frame,
            Err(why) => {
                ck.invalid(&at.key("frame_id"), format!("{frame:?} {why}"));
                dd.frame_id.clone()
            }
        },
    };
    Nav2Settings {
        endpoint: endpoint(ck, at, raw.endpoint, raw.in_process_sim, Endpoint::Device),
        driver: Nav2Config {
            domain_id,
            action: ros_name(ck, &at.key("action"), raw.action, &dd.action),
            frame_id,
            pose_topic: ros_name(ck, &at.key("pose_topic"), raw.pose_topic, &dd.pose_topic),
            odom_topic: ros_name(ck, &at.key("odom_topic"), raw.odom_topic, &dd.odom_topic),
            odom_max_age: ck.timeout(
                &at.key("odom_max_age_secs"),
                raw.odom_max_age_secs,
                dd.odom_max_age,
            ),
            moving_above_m_s: raw.moving_above_m_s.map_or(dd.moving_above_m_s, |v| {
                ck.between(&at.key("moving_above_m_s"), v, 0.0, MAX_STILL_M_S)
            }),
            moving_above_rad_s: raw.moving_above_deg_s.map_or(dd.moving_above_rad_s, |v| {
                ck.between(&at.key("moving_above_deg_s"), v, 0.0, MAX_STILL_DEG_S)
                    .to_radians()
            }),
            server_timeout: ck.timeout(
                &at.key("server_timeout_secs"),
                raw.server_timeout_secs,
                dd.server_timeout,
            ),
            feedback_timeout: ck.timeout(
                &at.key("feedback_timeout_secs"),
                raw.feedback_timeout_secs,
                dd.feedback_timeout,
            ),
            pose_max_age: ck.timeout(
                &at.key("pose_max_age_secs"),
                raw.pose_max_age_secs,
                dd.pose_max_age,
            ),
            cancel_timeout: ck.timeout(
                &at.key("cancel_timeout_secs"),
                raw.cancel_timeout_secs,
                dd.cancel_timeout,
            ),
            loopback_only: raw.localhost_only.unwrap_or(false),
        },
    }
}

#[cfg(test)]
mod tests {
    use std::time::Duration;

    use crate::config::{BaseBackend, Endpoint};

    use crate::config::tests::carrier;

    #[test]
    fn the_nav2_keys_validate_with_located_errors() {
        let c = carrier(
            "[base]\nbackend = \"nav2\"\ndomain_id = 42\naction = \"/robot1/navigate_to_pose\"\npose_topic = \"/robot1/amcl_pose\"\nfeedback_timeout_secs = 3\nodom_topic = \"/robot1/odom\"\nmoving_above_deg_s = 1.0\n",
        )
        .expect("valid");
        assert_eq!(c.base.backend, BaseBackend::Nav2);
        let d = &c.base.nav2.driver;
        assert_eq!(d.domain_id, 42);
        assert_eq!(d.action, "/robot1/navigate_to_pose");
        assert_eq!(d.pose_topic, "/robot1/amcl_pose");
        assert_eq!(d.frame_id, "map");
        assert_eq!(d.feedback_timeout, Duration::from_secs(3));
        assert_eq!(d.odom_topic, "/robot1/odom");
        assert!((d.moving_above_rad_s - 1f64.to_radians()).abs() < 1e-15);
        assert_eq!(d.moving_above_m_s, 0.005);
        assert_eq!(c.base.nav2.endpoint, Endpoint::Device);

        let e = carrier(
            "[base]\nbackend = \"nav2\"\ndomain_id = 233\naction = \"navigate to pose\"\nframe_id = \"/map\"\npose_max_age_secs = 0\nmoving_above_m_s = -0.1\n",
        )
        .expect_err("bad");
        assert!(
            e.contains("c.toml:3:13: base.domain_id: must be between 0 and 232, got 233"),
            "{e}"
        );
        assert!(
            e.contains("c.toml:4:10: base.action: \"navigate to pose\" is not a ROS 2 name"),
            "{e}"
        );
        assert!(
            e.contains("c.toml:5:12: base.frame_id: \"/map\" must not start"),
            "{e}"
        );
        assert!(e.contains("base.pose_max_age_secs:"), "{e}");
        assert!(
            e.contains("c.toml:7:20: base.moving_above_m_s: must be between 0 and 0.5, got -0.1"),
            "{e}"
        );
        let e = carrier("[base]\ndomain_id = 3\n").expect_err("sim");
        assert!(
            e.contains("c.toml:2:13: base.domain_id: is for the nav2 backend"),
            "{e}"
        );
        let e = carrier("[base]\nbackend = \"ros\"\n").expect_err("unknown");
        assert!(
            e.contains("unknown backend \"ros\"; this build has: sim, nav2"),
            "{e}"
        );
    }
}
