//! The carrier file's `[ros2]` table: the executive on the ROS 2 graph
//! (`enabled`), where (`domain_id`, `namespace`, `localhost_only`), and
//! whether anyone on that domain may abort the mission (`allow_abort`).
//! Every key is optional; the table's absence leaves ROS 2 off.

use mavlaunch_hal::ros2::{MAX_DOMAIN_ID, check_absolute_ros_name};
use serde::Deserialize;

use super::source::ConfigPath;
use super::validate::Checker;

/// The validated `[ros2]` settings.
#[derive(Debug, Clone, PartialEq)]
pub struct Ros2Settings {
    /// `run` and the daemon publish the mission on ROS 2 and serve
    /// `~/abort`. A build without the `ros2` feature refuses to start.
    pub enabled: bool,
    /// `ROS_DOMAIN_ID`, 0 to 232.
    pub domain_id: u16,
    /// The executive's private namespace: `~/state` is
    /// `<namespace>/state`. Absolute.
    pub namespace: String,
    /// DDS on 127.0.0.1 only (`ROS_LOCALHOST_ONLY`).
    pub localhost_only: bool,
    /// `~/abort` runs the abort ladder; otherwise it is refused. Anyone
    /// on the DDS domain can call it: a ROS domain is no access control.
    pub allow_abort: bool,
}

impl Default for Ros2Settings {
    fn default() -> Self {
        Self {
            enabled: false,
            domain_id: 0,
            namespace: "/mavlaunch".into(),
            localhost_only: false,
            allow_abort: false,
        }
    }
}

/// The `[ros2]` table, as read.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields, expecting = "a table")]
pub(super) struct RawRos2 {
    enabled: Option<bool>,
    domain_id: Option<u64>,
    namespace: Option<String>,
    localhost_only: Option<bool>,
    allow_abort: Option<bool>,
}

/// Validates the `[ros2]` table.
pub(super) fn ros2(ck: &mut Checker, at: &ConfigPath, raw: RawRos2) -> Ros2Settings {
    let d = Ros2Settings::default();
    let domain_id = raw.domain_id.map_or(d.domain_id, |n| {
        ck.count_between(&at.key("domain_id"), n, 0, u64::from(MAX_DOMAIN_ID))
            .min(u64::from(MAX_DOMAIN_ID)) as u16
    });
    let namespace = match raw.namespace {
        None => d.namespace.clone(),
        Some(ns) => match check_absolute_ros_name(&ns) {
            Ok(()) => ns,
            Err(why) => {
                ck.invalid(
                    &at.key("namespace"),
                    format!("{ns:?} is not a ROS 2 namespace: it {why}"),
                );
                d.namespace.clone()
            }
        },
    };
    Ros2Settings {
        enabled: raw.enabled.unwrap_or(d.enabled),
        domain_id,
        namespace,
        localhost_only: raw.localhost_only.unwrap_or(d.localhost_only),
        allow_abort: raw.allow_abort.unwrap_or(d.allow_abort),
    }
}

#[cfg(test)]
mod tests {

    use crate::config::tests::carrier;

    #[test]
    fn the_ros2_table_validates_with_located_errors() {
        let c = carrier("name = \"x\"\n").expect("valid");
        assert!(!c.ros2.enabled);
        assert_eq!(c.ros2.namespace, "/mavlaunch");
        assert!(!c.ros2.allow_abort);

        let c = carrier(
            "[ros2]\nenabled = true\ndomain_id = 7\nnamespace = \"/robot1/mavlaunch\"\nallow_abort = true\nlocalhost_only = true\n",
        )
        .expect("valid");
        let r = &c.ros2;
        assert!(r.enabled && r.allow_abort && r.localhost_only);
        assert_eq!(
            (r.domain_id, r.namespace.as_str()),
            (7, "/robot1/mavlaunch")
        );

        let e = carrier(
            "[ros2]\nenabled = true\ndomain_id = 300\nnamespace = \"mavlaunch\"\nabort = true\n",
        )
        .expect_err("bad");
        assert!(
            e.contains("c.toml:3:13: ros2.domain_id: must be between 0 and 232, got 300"),
            "{e}"
        );
        assert!(
            e.contains("c.toml:4:13: ros2.namespace: \"mavlaunch\" is not a ROS 2 namespace: it must be absolute"),
            "{e}"
        );
        assert!(e.contains("c.toml:5:1: ros2.abort: unknown key"), "{e}");
        let e = carrier("[ros2]\nnamespace = \"/a//b\"\n").expect_err("bad");
        assert!(e.contains("c.toml:2:13: ros2.namespace:"), "{e}");
    }
}
