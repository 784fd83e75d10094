//! The `endpoint` key of a real driver's backend table: absent, the real
//! device at the table's address keys; `"in-process"`, the product's own
//! protocol simulator, which `run` and the daemon start in-process on
//! loopback. Its old spelling `in_process_sim` (true or false) still loads
//! for one release, with a deprecation warning naming the new one.

use super::source::ConfigPath;
use super::validate::Checker;

/// Where a real driver's device is: a backend's `endpoint` key.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Endpoint {
    /// The real device, at the backend's address keys (no `endpoint`).
    #[default]
    Device,
    /// The product's own protocol simulator, which `run` and the daemon
    /// start in-process on loopback, backed by the simulated carrier's
    /// device (`endpoint = "in-process"`).
    InProcess,
}

/// The one value `endpoint` accepts.
const IN_PROCESS: &str = "in-process";

/// A backend table's `endpoint` key at `at`, or its old spelling
/// `in_process_sim` (a deprecation note names the new one); `absent` when
/// neither is given. Both given is an error naming both.
pub(super) fn endpoint(
    ck: &mut Checker,
    at: &ConfigPath,
    endpoint: Option<String>,
    in_process_sim: Option<bool>,
    absent: Endpoint,
) -> Endpoint {
    match (endpoint, in_process_sim) {
        (Some(_), Some(_)) => {
            ck.invalid(
                &at.key("in_process_sim"),
                "give `endpoint` or its old spelling `in_process_sim`, not both",
            );
            absent
        }
        (Some(raw), None) if raw == IN_PROCESS => Endpoint::InProcess,
        (Some(raw), None) => {
            ck.invalid(
                &at.key("endpoint"),
                format!(
                    "unknown endpoint {raw:?}; accepted: {IN_PROCESS:?} (the protocol \
                     simulator started in-process), or no `endpoint` (the device at the \
                     address keys)"
                ),
            );
            absent
        }
        (None, Some(true)) => {
            ck.deprecated(
                &at.key("in_process_sim"),
                format!("`in_process_sim = true` is deprecated; write `endpoint = {IN_PROCESS:?}`"),
            );
            Endpoint::InProcess
        }
        (None, Some(false)) => {
            ck.deprecated(
                &at.key("in_process_sim"),
                "`in_process_sim = false` is deprecated; leave it out (no `endpoint`: the device at the address keys)",
            );
            Endpoint::Device
        }
        (None, None) => absent,
    }
}

#[cfg(test)]
mod tests {
    use crate::config::tests::{carrier, carrier_warnings};
    use crate::config::{ArmBackend, Carrier, Endpoint, GripperBackend, MavBackend};

    /// The carrier `old` spells, and the warnings it logged, after checking
    /// it is the carrier `new` spells, which logs none.
    fn same_as(old: &str, new: &str) -> String {
        let (old_carrier, warnings) = carrier_warnings(old);
        let (new_carrier, none) = carrier_warnings(new);
        assert_eq!(old_carrier, new_carrier, "{old} vs {new}");
        assert!(new_carrier.is_ok(), "{new_carrier:?}");
        assert_eq!(none, "", "{new}");
        warnings
    }

    #[test]
    fn in_process_sim_true_is_endpoint_in_process_with_a_warning() {
        for (table, backend) in [
            ("arm", "ur"),
            ("gripper", "robotiq-urcap"),
            ("gripper", "robotiq-rtu"),
            ("base", "nav2"),
        ] {
            let warnings = same_as(
                &format!("[{table}]\nbackend = \"{backend}\"\nin_process_sim = true\n"),
                &format!("[{table}]\nbackend = \"{backend}\"\nendpoint = \"in-process\"\n"),
            );
            assert!(
                warnings.contains(&format!(
                    "c.toml:3:1: {table}.in_process_sim: `in_process_sim = true` is deprecated; \
                     write `endpoint = \"in-process\"`"
                )),
                "{warnings}"
            );
        }
        let Ok(c) = carrier("[arm]\nbackend = \"ur\"\nin_process_sim = true\n") else {
            panic!("loads")
        };
        assert_eq!(c.arm.ur.endpoint, Endpoint::InProcess);
    }

    #[test]
    fn in_process_sim_false_is_no_endpoint_with_a_warning() {
        let warnings = same_as(
            "[arm]\nbackend = \"ur\"\nhost = \"192.168.1.20\"\nin_process_sim = false\n",
            "[arm]\nbackend = \"ur\"\nhost = \"192.168.1.20\"\n",
        );
        assert!(
            warnings.contains(
                "c.toml:4:1: arm.in_process_sim: `in_process_sim = false` is deprecated; \
                 leave it out (no `endpoint`: the device at the address keys)"
            ),
            "{warnings}"
        );
        let Ok(c) = carrier("[base]\nbackend = \"nav2\"\nin_process_sim = false\n") else {
            panic!("loads")
        };
        assert_eq!(c.base.nav2.endpoint, Endpoint::Device);
        // A real gripper still needs its address without the simulator.
        let e = carrier("[gripper]\nbackend = \"robotiq-urcap\"\nin_process_sim = false\n")
            .expect_err("no address");
        assert!(
            e.contains("gripper: missing required key `urcap_addr`"),
            "{e}"
        );
    }

    #[test]
    fn the_mav_s_sim_backend_is_the_tello_in_process_with_a_warning() {
        let warnings = same_as(
            "[mav]\nbackend = \"sim\"\n",
            "[mav]\nbackend = \"tello\"\nendpoint = \"in-process\"\n",
        );
        assert!(
            warnings.contains(
                "c.toml:2:1: mav.backend: `backend = \"sim\"` is deprecated; write \
                 `backend = \"tello\"` and `endpoint = \"in-process\"`"
            ),
            "{warnings}"
        );
        let Ok(c) = carrier("[mav]\nbackend = \"sim\"\n") else {
            panic!("loads")
        };
        assert_eq!(
            (c.mav.backend, c.mav.endpoint),
            (MavBackend::Tello, Endpoint::InProcess)
        );
        // Without either key the MAV is the builtin's, the Tello in-process;
        // a backend without an endpoint is the real drone.
        assert_eq!(carrier(""), Ok(Carrier::builtin()));
        assert_eq!(Carrier::builtin().mav.endpoint, Endpoint::InProcess);
        let Ok(c) = carrier("[mav]\nbackend = \"tello\"\n") else {
            panic!("loads")
        };
        assert_eq!(c.mav.endpoint, Endpoint::Device);
    }

    #[test]
    fn the_old_and_the_new_spelling_together_are_an_error_naming_both() {
        let e =
            carrier("[arm]\nbackend = \"ur\"\nendpoint = \"in-process\"\nin_process_sim = true\n")
                .expect_err("both");
        assert!(
            e.contains(
                "c.toml:4:18: arm.in_process_sim: give `endpoint` or its old spelling \
                 `in_process_sim`, not both"
            ),
            "{e}"
        );
        let e = carrier("[mav]\nbackend = \"sim\"\nendpoint = \"in-process\"\n").expect_err("both");
        assert!(
            e.contains(
                "c.toml:3:12: mav.endpoint: give `backend = \"tello\"` with `endpoint`, or the \
                 old spelling `backend = \"sim\"` alone, not both"
            ),
            "{e}"
        );
    }

    #[test]
    fn an_endpoint_on_a_sim_backend_is_an_error() {
        let e = carrier("[arm]\nendpoint = \"in-process\"\n").expect_err("sim arm");
        assert!(
            e.contains("c.toml:2:12: arm.endpoint: is for the ur backend; the sim backend is simulated already"),
            "{e}"
        );
        let e = carrier("[gripper]\nbackend = \"sim\"\nendpoint = \"in-process\"\n")
            .expect_err("sim gripper");
        assert!(
            e.contains("c.toml:3:12: gripper.endpoint: is for a real driver's backend"),
            "{e}"
        );
        let e = carrier("[base]\nendpoint = \"in-process\"\n").expect_err("sim base");
        assert!(
            e.contains("c.toml:2:12: base.endpoint: is for the nav2 backend"),
            "{e}"
        );
        let Ok(c) = carrier("[gripper]\nbackend = \"robotiq-rtu\"\nendpoint = \"in-process\"\n")
        else {
            panic!("loads")
        };
        assert_eq!(
            (c.gripper.backend, c.gripper.robotiq.endpoint),
            (GripperBackend::RobotiqRtu, Endpoint::InProcess)
        );
        assert_eq!(Carrier::builtin().arm.backend, ArmBackend::Sim);
    }

    #[test]
    fn an_unknown_endpoint_is_an_error_listing_the_accepted() {
        for table in ["[arm]\nbackend = \"ur\"", "[mav]\nbackend = \"tello\""] {
            let e = carrier(&format!("{table}\nendpoint = \"loopback\"\n")).expect_err("unknown");
            let name = &table[1..4];
            assert!(
                e.contains(&format!(
                    "c.toml:3:12: {name}.endpoint: unknown endpoint \"loopback\"; accepted: \
                     \"in-process\" (the protocol simulator started in-process), or no \
                     `endpoint` (the device at the address keys)"
                )),
                "{e}"
            );
        }
    }
}
