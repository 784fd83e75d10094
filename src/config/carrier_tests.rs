use std::f64::consts::FRAC_PI_2;

use mavlaunch_hal::models::kinematics::{DhParams, JointLimits};
use nalgebra::{Point3, Vector3};

use super::*;
use crate::config::{CarrierBox, CollisionConfig};
use crate::config::{ConfigErrors, Format, carrier_from_str};
use mavlaunch_hal::models::takeoff::{TakeoffParams, predict_takeoff};

fn toml(text: &str) -> Result<Carrier, ConfigErrors> {
    carrier_from_str(text, "c.toml", Format::Toml)
}

/// The rendered errors of an invalid carrier.
fn errors(text: &str) -> Vec<String> {
    match toml(text) {
        Ok(carrier) => panic!("expected errors, got {carrier:?}"),
        Err(errors) => errors.iter().map(ToString::to_string).collect(),
    }
}

#[test]
fn an_empty_file_is_the_builtin_carrier() {
    assert_eq!(toml(""), Ok(Carrier::builtin()));
    assert_eq!(
        carrier_from_str("", "c.yaml", Format::Yaml),
        Ok(Carrier::builtin())
    );
    assert_eq!(Carrier::default(), Carrier::builtin());
}

#[test]
fn the_paper_carrier_file_is_the_builtin() {
    let text = include_str!("../../missions/carriers/paper-carrier.toml");
    assert_eq!(toml(text), Ok(Carrier::builtin()));
}

#[test]
fn builtin_geometry() {
    let c = Carrier::builtin();
    assert_eq!(c.arm.model, ArmModel::Ur5e);
    assert_eq!(
        c.arm.base_from_arm.translation.vector,
        Vector3::new(0.20, 0.0, 0.60)
    );
    assert_eq!(c.gripper.stroke_m, 0.140);
    assert_eq!(c.gripper.max_force_n, 125.0);
    assert_eq!(c.mav.size_m, Vector3::new(0.098, 0.0925, 0.041));
    assert_eq!(c.mav.mass_kg, 0.080);
    // Pitch -90 deg: the MAV's forward axis (x) is the gripper's +z
    // (approach), its up axis (z) the gripper's -x.
    let m = c.mav.gripper_from_mav;
    assert!((m * Point3::new(1.0, 0.0, 0.0) - Point3::new(0.0, 0.0, 1.0)).norm() < 1e-12);
    assert!((m * Point3::new(0.0, 0.0, 1.0) - Point3::new(-1.0, 0.0, 0.0)).norm() < 1e-12);
}

#[test]
fn keys_override_and_degrees_become_radians() {
    let text = "name = \"big\"\n\
                [arm]\nmodel = \"ur10e\"\nbase_from_arm = { rpy_deg = [0, 0, 90] }\n\
                [gripper]\nstroke_m = 0.085\nmax_force_n = 235\n\
                [mav]\nsize_m = [0.2, 0.2, 0.1]\nmass_kg = 0.3\n";
    let Ok(c) = toml(text) else { panic!("valid") };
    assert_eq!(c.name, "big");
    assert_eq!(c.arm.model, ArmModel::Ur10e);
    // A pose given in part: the rest is zero, not the builtin's value.
    assert_eq!(c.arm.base_from_arm.translation.vector, Vector3::zeros());
    let (roll, pitch, yaw) = c.arm.base_from_arm.rotation.euler_angles();
    assert!(roll.abs() < 1e-12 && pitch.abs() < 1e-12 && (yaw - FRAC_PI_2).abs() < 1e-12);
    assert_eq!(c.gripper.stroke_m, 0.085);
    assert_eq!(c.gripper.max_force_n, 235.0);
    assert_eq!(c.mav.size_m, Vector3::new(0.2, 0.2, 0.1));
    assert_eq!(c.mav.mass_kg, 0.3);
    // Untouched sections keep the builtin values.
    assert_eq!(c.camera, Carrier::builtin().camera);
}

#[test]
fn every_rule_has_its_message() {
    let text = "\
name = \"\"
[arm]
model = \"ur7\"
backend = \"rtde\"
base_from_arm = { xyz_m = [0, 0, 11] }
[gripper]
stroke_m = 0.5
max_force_n = 0
flange_from_gripper = { rpy_deg = [0, 0, nan] }
[camera]
backend = \"kinect\"
[mav]
size_m = [0.1, 0, 1.5]
mass_kg = 6
backend = \"mavlink\"
[base]
backend = \"ros\"
";
    assert_eq!(
        errors(text),
        [
            "c.toml:1:8: name: must not be empty",
            "c.toml:3:9: arm.model: unknown arm model \"ur7\"; accepted: ur3e, ur5e, ur10e, ur16e",
            "c.toml:4:11: arm.backend: unknown backend \"rtde\"; this build has: sim, ur",
            "c.toml:5:34: arm.base_from_arm.xyz_m[2]: must be between -10 and 10, got 11.0",
            "c.toml:7:12: gripper.stroke_m: must be greater than 0 and at most 0.3, got 0.5",
            "c.toml:8:15: gripper.max_force_n: must be greater than 0 and at most 1000, got 0.0",
            "c.toml:9:42: gripper.flange_from_gripper.rpy_deg[2]: must be a finite number, got NaN",
            "c.toml:11:11: camera.backend: unknown backend \"kinect\"; this build has: sim, bag, realsense",
            "c.toml:13:16: mav.size_m[1]: must be greater than 0 and at most 1, got 0.0",
            "c.toml:13:19: mav.size_m[2]: must be greater than 0 and at most 1, got 1.5",
            "c.toml:14:11: mav.mass_kg: must be greater than 0 and at most 5, got 6.0",
            "c.toml:15:11: mav.backend: unknown backend \"mavlink\"; this build has: sim, tello",
            "c.toml:17:11: base.backend: unknown backend \"ros\"; this build has: sim, nav2",
        ]
    );
}

#[test]
fn typos_and_wrong_types_are_all_reported() {
    let text = "\
[arm]
modle = \"ur5e\"
[gripper]
stroke_m = \"wide\"
[mav]
size_m = [0.1, 0.1]
";
    assert_eq!(
        errors(text),
        [
            "c.toml:2:1: arm.modle: unknown key; did you mean `model`?",
            "c.toml:4:12: gripper.stroke_m: invalid type: string \"wide\", expected f64",
            "c.toml:6:10: mav.size_m: invalid length 2, expected an array of length 3",
        ]
    );
}

#[test]
fn yaml_carriers_are_located_too() {
    let text = "arm:\n  model: ur5e\n  backend: rtde\nmav:\n  mass_kg: -1\n";
    let Err(errors) = carrier_from_str(text, "c.yaml", Format::Yaml) else {
        panic!("invalid")
    };
    let lines: Vec<String> = errors.iter().map(ToString::to_string).collect();
    assert_eq!(
        lines,
        [
            "c.yaml:3:12: arm.backend: unknown backend \"rtde\"; this build has: sim, ur",
            "c.yaml:5:12: mav.mass_kg: must be greater than 0 and at most 5, got -1.0",
        ]
    );
}

#[test]
fn builtin_arm_kinematics() {
    let c = Carrier::builtin();
    let kin = c.arm_kinematics();
    assert_eq!(kin.dh, DhParams::ur5e());
    assert_eq!(kin.limits, JointLimits::ur_default());
    assert_eq!(kin.flange_from_tool, c.gripper.flange_from_gripper);
    assert_eq!(c.arm.max_velocity_rad_s, [std::f64::consts::PI; 6]);
    assert_eq!(c.arm.max_acceleration_rad_s2, [std::f64::consts::TAU; 6]);
    // The tool is the gripper's virtual end-effector, 0.2 m beyond the
    // flange (UR5e zero pose: the flange faces -y).
    let tool = kin.base_from_tool(&[0.0; 6]).translation.vector;
    assert!((tool - Vector3::new(-0.8172, -0.2329 - 0.2, 0.0628)).norm() < 1e-12);
}

#[test]
fn the_dh_example_in_the_paper_carrier_is_the_ur5e_table() {
    let text = include_str!("../../missions/carriers/paper-carrier.toml");
    let Some(example) = text.lines().find(|l| l.starts_with("#   dh = ")) else {
        panic!("the paper carrier shows a dh table")
    };
    let uncommented = text.replace(example, example.trim_start_matches("#   "));
    assert_ne!(uncommented, text);
    assert_eq!(toml(&uncommented), Ok(Carrier::builtin()));
}

#[test]
fn the_model_picks_dh_and_speeds_unless_the_file_gives_them() {
    let Ok(c) = toml("[arm]\nmodel = \"ur10e\"\n") else {
        panic!("valid")
    };
    assert_eq!(c.arm.dh, DhParams::ur10e());
    assert_eq!(
        c.arm.max_velocity_rad_s,
        [120.0, 120.0, 180.0, 180.0, 180.0, 180.0].map(f64::to_radians)
    );
    let Ok(c) = toml("[arm]\nmodel = \"ur3e\"\n") else {
        panic!("valid")
    };
    assert_eq!(c.arm.dh, DhParams::ur3e());
    assert_eq!(c.arm.max_velocity_rad_s[5], 360f64.to_radians());
    assert_eq!(ArmModel::Ur16e.dh(), DhParams::ur16e());

    let text = "[arm]\nmodel = \"ur3e\"\n\
                dh = { d_m = [0.2, 0, 0, 0.15, 0.1, 0.1], a_m = [0, -0.3, -0.25, 0, 0, 0], \
                alpha_deg = [90, 0, 0, 90, -90, 0] }\n\
                joint_limits_deg = { min = [-180, -360, -170, -360, -360, -360] }\n\
                max_velocity_deg_s = [90, 90, 90, 90, 90, 90]\n\
                max_acceleration_deg_s2 = [100, 100, 100, 200, 200, 2000]\n";
    let Ok(c) = toml(text) else { panic!("valid") };
    assert_eq!(c.arm.dh.d_m, [0.2, 0.0, 0.0, 0.15, 0.1, 0.1]);
    assert_eq!(c.arm.dh.a_m, [0.0, -0.3, -0.25, 0.0, 0.0, 0.0]);
    assert_eq!(
        c.arm.dh.alpha_rad,
        mavlaunch_hal::models::kinematics::UR_ALPHA_RAD
    );
    // A bound given in part: the other keeps its default.
    assert_eq!(c.arm.joint_limits.min_rad[0], -std::f64::consts::PI);
    assert_eq!(c.arm.joint_limits.max_rad, [std::f64::consts::TAU; 6]);
    assert_eq!(c.arm.max_velocity_rad_s, [std::f64::consts::FRAC_PI_2; 6]);
    assert_eq!(c.arm.max_acceleration_rad_s2[5], 2000f64.to_radians());
    let kin = c.arm_kinematics();
    assert_eq!(kin.dh, c.arm.dh);
    assert_eq!(kin.limits, c.arm.joint_limits);
}

#[test]
fn every_arm_rule_has_its_message() {
    let text = "\
[arm]
dh = { d_m = [0.2, 0, 0, 0.15, 0.1, 3], a_m = [0, -0.3, 0, 0.1, 0, 0], alpha_deg = [90, 0, 45, 90, -90, 0] }
joint_limits_deg = { min = [-400, 0, 10, -360, -360, -360], max = [360, 0, 5, 360, 360, 360] }
max_velocity_deg_s = [0, 180, 180, 400, 180, nan]
max_acceleration_deg_s2 = [360, 360, 360, 360, 360, 2500]
";
    assert_eq!(
        errors(text),
        [
            "c.toml:2:37: arm.dh.d_m[5]: must be between -2 and 2, got 3.0",
            "c.toml:3:29: arm.joint_limits_deg.min[0]: must be between -360 and 360, got -400.0",
            "c.toml:3:73: arm.joint_limits_deg.max[1]: must be greater than min[1] (0), got 0.0",
            "c.toml:3:76: arm.joint_limits_deg.max[2]: must be greater than min[2] (10), got 5.0",
            "c.toml:4:23: arm.max_velocity_deg_s[0]: must be greater than 0 and at most 360, got 0.0",
            "c.toml:4:36: arm.max_velocity_deg_s[3]: must be greater than 0 and at most 360, got 400.0",
            "c.toml:4:46: arm.max_velocity_deg_s[5]: must be a finite number, got NaN",
            "c.toml:5:53: arm.max_acceleration_deg_s2[5]: must be greater than 0 and at most 2000, got 2500.0",
        ]
    );
    // With every value in range, the UR form is checked, rule by rule.
    let text = "\
[arm]
dh = { d_m = [0.2, 0.1, 0, -0.1, 0.1, 0.1], a_m = [0, -0.3, 0, 0.1, 0, 0], alpha_deg = [90, 0, 45, 90, -90, 0] }
";
    assert_eq!(
        errors(text),
        [
            "c.toml:2:28: arm.dh.d_m[3]: d_m[1] + d_m[2] + d_m[3] must not be 0: it is the shoulder offset (the analytic IK needs the UR form)",
            "c.toml:2:61: arm.dh.a_m[2]: must not be 0: it is the forearm (the analytic IK needs the UR form)",
            "c.toml:2:64: arm.dh.a_m[3]: must be 0 (the analytic IK needs the UR form), got 0.1",
            "c.toml:2:96: arm.dh.alpha_deg[2]: must be 0 (the analytic IK needs the UR form), got 45.0",
        ]
    );
    let text = "\
[arm]
dh = { a_m = [0, -0.3, -0.2, 0, 0, 0] }
joint_limits_deg = { min = [10, 0, 0, 0, 0, 0], maxx = [1, 2, 3, 4, 5, 6] }
max_velocity_deg_s = [180, 180]
";
    assert_eq!(
        errors(text),
        [
            "c.toml:2:1: arm.dh: missing required key `d_m`",
            "c.toml:2:1: arm.dh: missing required key `alpha_deg`",
            "c.toml:3:49: arm.joint_limits_deg.maxx: unknown key; did you mean `max`?",
            "c.toml:4:22: arm.max_velocity_deg_s: invalid length 2, expected an array of length 6",
        ]
    );
}

#[test]
fn a_larger_model_in_yaml_gets_its_own_speeds() {
    let text = include_str!("../../missions/carriers/long-reach.yaml");
    let Ok(c) = carrier_from_str(text, "long-reach.yaml", Format::Yaml) else {
        panic!("valid")
    };
    assert_eq!(c.arm.dh, DhParams::ur10e());
    assert_eq!(c.arm.max_velocity_rad_s[0], 120f64.to_radians());
    assert_eq!(
        c.arm_kinematics().flange_from_tool,
        c.gripper.flange_from_gripper
    );
}

#[test]
fn the_collision_table_defaults_to_the_ur5e_model() {
    let c = Carrier::builtin().collision;
    assert_eq!(c, CollisionConfig::builtin());
    assert_eq!(c.link_margin_m, 0.0);
    assert_eq!(c.link_scale, 1.0);
    assert_eq!(c.gripper_length_m, 0.23);
    assert_eq!(c.camera_radius_m, 0.04);
    assert_eq!(c.mav_margin_m, 0.01);
    assert!(c.dock_plate);
    assert_eq!(
        c.carrier_boxes,
        [
            CarrierBox {
                center_in_base: Point3::new(0.0, 0.0, 0.2),
                size_m: Vector3::new(0.9, 0.6, 0.4),
            },
            CarrierBox {
                center_in_base: Point3::new(0.2, 0.0, 0.47),
                size_m: Vector3::new(0.16, 0.16, 0.14),
            },
        ]
    );
    // An empty table is the default too.
    assert_eq!(toml("[collision]\n").map(|c| c.collision), Ok(c));
}

#[test]
fn collision_keys_override() {
    let text = "\
[collision]
link_margin_m = 0.02
link_scale = 1.3
gripper_length_m = 0.3
camera_radius_m = 0.05
mav_margin_m = 0
carrier_boxes = [{ center_m = [0, 0, 0.25], size_m = [1.0, 0.7, 0.5] }]
dock_plate = false
";
    let Ok(c) = toml(text) else { panic!("valid") };
    let c = c.collision;
    assert_eq!(
        (c.link_margin_m, c.link_scale, c.gripper_length_m),
        (0.02, 1.3, 0.3)
    );
    assert_eq!((c.camera_radius_m, c.mav_margin_m), (0.05, 0.0));
    assert_eq!(
        c.carrier_boxes,
        [CarrierBox {
            center_in_base: Point3::new(0.0, 0.0, 0.25),
            size_m: Vector3::new(1.0, 0.7, 0.5),
        }]
    );
    assert!(!c.dock_plate);
    // No boxes at all is a carrier without a body (the plate aside).
    let Ok(c) = toml("[collision]\ncarrier_boxes = []\n") else {
        panic!("valid")
    };
    assert!(c.collision.carrier_boxes.is_empty() && c.collision.dock_plate);
    let yaml = "collision:\n  link_scale: 1.3\n  carrier_boxes:\n    - {center_m: [0, 0, 0.25], size_m: [1.0, 0.7, 0.5]}\n";
    let Ok(from_yaml) = carrier_from_str(yaml, "c.yaml", Format::Yaml) else {
        panic!("valid")
    };
    assert_eq!(from_yaml.collision.link_scale, 1.3);
    assert_eq!(from_yaml.collision.carrier_boxes.len(), 1);
}

#[test]
fn every_collision_rule_has_its_message() {
    let text = "\
[collision]
link_margin_m = 0.2
link_scale = 0.9
gripper_length_m = 0.1
camera_radius_m = 0
mav_margin_m = -0.01
carrier_boxes = [
  { center_m = [0, 0, 11], size_m = [1, 0, 0.5] },
  { size_m = [1, 1, 1] },
  { center_m = [0, 0, 0], size_m = [1, 1, 1], yaw_deg = 5 },
]
dock_plate = \"yes\"
";
    assert_eq!(
        errors(text),
        [
            "c.toml:2:17: collision.link_margin_m: must be between 0 and 0.1, got 0.2",
            "c.toml:3:14: collision.link_scale: must be between 1 and 2, got 0.9",
            "c.toml:4:20: collision.gripper_length_m: must be between 0.17 and 0.6, got 0.1",
            "c.toml:5:19: collision.camera_radius_m: must be greater than 0 and at most 0.2, got 0.0",
            "c.toml:6:16: collision.mav_margin_m: must be between 0 and 0.1, got -0.01",
            "c.toml:8:23: collision.carrier_boxes[0].center_m[2]: must be between -10 and 10, got 11.0",
            "c.toml:8:41: collision.carrier_boxes[0].size_m[1]: must be greater than 0 and at most 10, got 0.0",
            "c.toml:9:3: collision.carrier_boxes[1]: missing required key `center_m`",
            "c.toml:10:47: collision.carrier_boxes[2].yaw_deg: unknown key; expected one of `center_m`, `size_m`",
            "c.toml:12:14: collision.dock_plate: invalid type: string \"yes\", expected a boolean",
        ]
    );
    let many = format!(
        "[collision]\ncarrier_boxes = [{}]\n",
        ["{ center_m = [0, 0, 0], size_m = [1, 1, 1] }"; 33].join(", ")
    );
    assert_eq!(
        errors(&many),
        ["c.toml:2:17: collision.carrier_boxes: at most 32 boxes, got 33"]
    );
}

#[test]
fn the_takeoff_keys_default_to_the_takeoff_model() {
    let mav = Carrier::builtin().mav;
    assert_eq!(mav, crate::config::MavConfig::builtin());
    assert_eq!(
        (
            mav.thrust_time_constant_secs,
            mav.thrust_delay_secs,
            mav.thrust_to_weight
        ),
        (0.07, 0.15, 1.8)
    );
    assert_eq!((mav.altitude_kp_per_s2, mav.altitude_kd_per_s), (16.0, 8.0));
    assert_eq!((mav.drift_margin_m, mav.guard_margin_m), (0.05, 0.02));
    assert_eq!(mav.takeoff_params(), TakeoffParams::default());
    // What paper-carrier.toml says of it.
    let Ok(takeoff) = predict_takeoff(&mav.takeoff_params()) else {
        panic!("the default takeoff settles")
    };
    assert!((takeoff.dip_m - 0.49).abs() < 0.005, "{}", takeoff.dip_m);
    assert!((takeoff.settle_time_s - 2.2).abs() < 0.05);
    // An empty table is the default too.
    assert_eq!(toml("[mav]\n").map(|c| c.mav), Ok(mav));
}

#[test]
fn takeoff_keys_override() {
    let text = "\
[mav]
thrust_time_constant_secs = 0.1
thrust_delay_secs = 0
thrust_to_weight = 2.5
altitude_kp_per_s2 = 25
altitude_kd_per_s = 10
drift_margin_m = 0.1
guard_margin_m = 0
";
    let Ok(c) = toml(text) else { panic!("valid") };
    let m = &c.mav;
    assert_eq!(
        (
            m.thrust_time_constant_secs,
            m.thrust_delay_secs,
            m.thrust_to_weight
        ),
        (0.1, 0.0, 2.5)
    );
    assert_eq!((m.altitude_kp_per_s2, m.altitude_kd_per_s), (25.0, 10.0));
    assert_eq!((m.drift_margin_m, m.guard_margin_m), (0.1, 0.0));
    assert_eq!(
        m.takeoff_params(),
        TakeoffParams {
            thrust_time_constant_secs: 0.1,
            thrust_delay_secs: 0.0,
            thrust_to_weight: 2.5,
            kp_per_s2: 25.0,
            kd_per_s: 10.0,
            drift_margin_m: 0.1,
            ..TakeoffParams::default()
        }
    );
    // The rest of the table keeps its defaults.
    assert_eq!(m.size_m, Carrier::builtin().mav.size_m);
    let yaml = "mav:\n  thrust_to_weight: 2.5\n  guard_margin_m: 0.05\n";
    let Ok(from_yaml) = carrier_from_str(yaml, "c.yaml", Format::Yaml) else {
        panic!("valid")
    };
    assert_eq!(from_yaml.mav.thrust_to_weight, 2.5);
    assert_eq!(from_yaml.mav.guard_margin_m, 0.05);
}

#[test]
fn the_takeoff_s_old_seconds_keys_load_with_a_warning() {
    let (old, warnings) = crate::config::tests::carrier_warnings(
        "[mav]\nthrust_time_constant_s = 0.1\nthrust_delay_s = 0.2\n",
    );
    let (new, none) = crate::config::tests::carrier_warnings(
        "[mav]\nthrust_time_constant_secs = 0.1\nthrust_delay_secs = 0.2\n",
    );
    assert_eq!(old, new);
    assert_eq!(
        new.map(|c| (c.mav.thrust_time_constant_secs, c.mav.thrust_delay_secs)),
        Ok((0.1, 0.2))
    );
    assert_eq!(none, "");
    for (line, old, new) in [
        (2, "thrust_time_constant_s", "thrust_time_constant_secs"),
        (3, "thrust_delay_s", "thrust_delay_secs"),
    ] {
        assert!(
            warnings.contains(&format!(
                "c.toml:{line}:1: mav.{old}: `{old}` is deprecated; write `{new}`"
            )),
            "{warnings}"
        );
    }
    // A bad value is reported under the key the file wrote.
    assert_eq!(
        errors("[mav]\nthrust_delay_s = 2.5\n"),
        ["c.toml:2:18: mav.thrust_delay_s: must be between 0 and 2, got 2.5"]
    );
    assert_eq!(
        errors("[mav]\nthrust_delay_secs = 0.1\nthrust_delay_s = 0.1\n"),
        [
            "c.toml:3:18: mav.thrust_delay_s: give `thrust_delay_secs` or its old spelling `thrust_delay_s`, not both"
        ]
    );
}

#[test]
fn every_takeoff_rule_has_its_message() {
    let text = "\
[mav]
thrust_time_constant_secs = 0
thrust_delay_secs = 2.5
thrust_to_weight = 1
altitude_kp_per_s2 = -1
altitude_kd_per_s = inf
drift_margin_m = 0.6
guard_margin_m = -0.01
";
    assert_eq!(
        errors(text),
        [
            "c.toml:2:29: mav.thrust_time_constant_secs: must be greater than 0 and at most 1, got 0.0",
            "c.toml:3:21: mav.thrust_delay_secs: must be between 0 and 2, got 2.5",
            "c.toml:4:20: mav.thrust_to_weight: must be greater than 1 and at most 5, got 1.0",
            "c.toml:5:22: mav.altitude_kp_per_s2: must be greater than 0 and at most 1000, got -1.0",
            "c.toml:6:21: mav.altitude_kd_per_s: must be a finite number, got inf",
            "c.toml:7:18: mav.drift_margin_m: must be between 0 and 0.5, got 0.6",
            "c.toml:8:18: mav.guard_margin_m: must be between 0 and 0.2, got -0.01",
        ]
    );
    let text = "[mav]\nthrust_to_weight = 5.5\naltitude_kd_per_s = 101\nguard_margin = 0.1\n";
    assert_eq!(
        errors(text),
        [
            "c.toml:2:20: mav.thrust_to_weight: must be greater than 1 and at most 5, got 5.5",
            "c.toml:3:21: mav.altitude_kd_per_s: must be greater than 0 and at most 100, got 101.0",
            "c.toml:4:1: mav.guard_margin: unknown key; did you mean `guard_margin_m`?",
        ]
    );
}

#[test]
fn the_altitude_hold_must_be_stable() {
    // kd = tau * kp is on the stability boundary: refused.
    let text =
        "[mav]\nthrust_time_constant_secs = 0.1\naltitude_kp_per_s2 = 40\naltitude_kd_per_s = 4\n";
    assert_eq!(
        errors(text),
        [
            "c.toml:4:21: mav.altitude_kd_per_s: must be greater than thrust_time_constant_secs * \
             altitude_kp_per_s2 (0.1 * 40 = 4) for a stable altitude hold (Routh-Hurwitz), got 4.0"
        ]
    );
    // The default kd is too soft for a slower lag: still reported on
    // `altitude_kd_per_s`, located at the table that leaves it out.
    let text = "name = \"slow\"\n[mav]\nthrust_time_constant_secs = 0.6\n";
    assert_eq!(
        errors(text),
        [
            "c.toml:2:1: mav.altitude_kd_per_s: must be greater than thrust_time_constant_secs * \
             altitude_kp_per_s2 (0.6 * 16 = 9.6) for a stable altitude hold (Routh-Hurwitz), \
             got 8.0"
        ]
    );
    let yaml = "mav:\n  altitude_kp_per_s2: 200\n";
    let Err(e) = carrier_from_str(yaml, "c.yaml", Format::Yaml) else {
        panic!("unstable")
    };
    assert_eq!(e.errors()[0].path, "mav.altitude_kd_per_s");
    assert_eq!(e.errors()[0].kind, crate::config::ErrorKind::Invalid);
    // A value out of its own range is reported once, not as unstable too.
    assert_eq!(errors("[mav]\nthrust_time_constant_secs = 2\n").len(), 1);
    // Just above the boundary is accepted.
    let text = "[mav]\nthrust_time_constant_secs = 0.1\naltitude_kp_per_s2 = 40\naltitude_kd_per_s = 4.01\n";
    assert!(toml(text).is_ok());
}

#[test]
fn every_accepted_takeoff_is_a_valid_model() {
    // The corners of every range: whatever the carrier file accepts, the
    // takeoff model accepts too (its step resolves the stiffest gains).
    let mut accepted = 0;
    for tau in [0.001, 1.0] {
        for delay in [0.0, 2.0] {
            for tw in [1.000_001, 5.0] {
                for kp in [1e-6, 1000.0] {
                    for kd in [1e-6, 100.0] {
                        let text = format!(
                            "[mav]\nthrust_time_constant_secs = {tau:?}\nthrust_delay_secs = {delay:?}\n\
                             thrust_to_weight = {tw:?}\naltitude_kp_per_s2 = {kp:?}\n\
                             altitude_kd_per_s = {kd:?}\ndrift_margin_m = 0.5\nguard_margin_m = 0.2\n"
                        );
                        match toml(&text) {
                            Ok(c) => {
                                assert_eq!(c.mav.takeoff_params().validate(), Ok(()), "{text}");
                                accepted += 1;
                            }
                            Err(e) => {
                                assert!(kd <= tau * kp, "{e}");
                                assert_eq!(e.errors().len(), 1);
                            }
                        }
                    }
                }
            }
        }
    }
    assert!(accepted >= 16, "{accepted}");
}

#[test]
fn tello_and_sim_tables_set_links_sensors_and_faults() {
    use mavlaunch_hal::Device;
    use mavlaunch_hal::sim::FaultEffect;
    let text = "[tello]\ndrone_addr = \"127.0.0.1:9000\"\ncommand_timeout_secs = 2.5\n\
                [sim]\ncamera = { resolution = \"640x480\", dropout_pct = 5 }\n\
                tello = { loss_pct = 20, battery_pct = 15, link_loss_after_secs = 30 }\n\
                [[sim.faults]]\ndevice = \"arm\"\ncall = \"execute\"\nnth = 2\n\
                effect = \"protective_stop\"\nat_fraction = 0.25\n\
                [[sim.faults]]\ndevice = \"camera\"\ncall = \"capture\"\neffect = \"drop_frame\"\n";
    let c = toml(text).unwrap_or_else(|e| panic!("valid: {e}"));
    assert_eq!(c.tello.drone_addr, "127.0.0.1:9000".parse().unwrap());
    assert_eq!(c.tello.command_timeout.as_secs_f64(), 2.5);
    assert_eq!((c.sim.camera.width_px, c.sim.camera.height_px), (640, 480));
    assert_eq!(c.sim.camera.dropout, 0.05);
    assert_eq!(c.sim.tello.loss_pct, 20.0);
    assert_eq!(c.sim.tello.battery_pct, 15.0);
    assert_eq!(c.sim.tello.link_loss_after_secs, Some(30.0));
    assert_eq!(c.sim.faults.len(), 2);
    assert_eq!(c.sim.faults[0].device, Device::Arm);
    assert_eq!(c.sim.faults[0].nth, 2);
    assert_eq!(
        c.sim.faults[0].effect,
        FaultEffect::ProtectiveStop { at_fraction: 0.25 }
    );
    assert_eq!(c.sim.faults[1].nth, 1);
    assert_eq!(c.sim.faults[1].effect, FaultEffect::DropFrame);
}

#[test]
fn bad_tello_and_sim_keys_are_located() {
    let text = "[tello]\ndrone_addr = \"tello.local\"\nread_retries = 99\n\
                [sim]\ncamera = { resolution = \"1024x768\" }\n\
                [[sim.faults]]\ndevice = \"arm\"\ncall = \"fly\"\neffect = \"timeout\"\n\
                [[sim.faults]]\ndevice = \"gripper\"\ncall = \"close\"\neffect = \"drop_frame\"\n\
                [[sim.faults]]\ndevice = \"mav\"\ncall = \"takeoff\"\neffect = \"timeout\"\n";
    assert_eq!(
        errors(text),
        [
            "c.toml:2:14: tello.drone_addr: must be an IP address and port such as \
             \"192.168.10.1:8889\", got \"tello.local\"",
            "c.toml:3:16: tello.read_retries: must be between 0 and 20, got 99",
            "c.toml:5:25: sim.camera.resolution: must be \"640x480\" or \"320x240\" \
             (the L515's depth modes), got \"1024x768\"",
            "c.toml:8:8: sim.faults[0].call: arm has no method \"fly\"; it has: state, \
             execute, stop, move_to_named, clear_protective_stop",
            "c.toml:13:10: sim.faults[1].effect: unknown effect \"drop_frame\" for the gripper; \
             effects: timeout, disconnect, protective_stop (arm), grasp_miss, slip (gripper), \
             drop_frame (camera), obstacle (the world, at a state or a time)",
            "c.toml:15:10: sim.faults[2].device: unknown device \"mav\"; faults go to: base, \
             arm, gripper, camera (the MAV's are in [sim.tello])",
        ]
    );
}

#[test]
fn an_obstacle_fault_is_a_box_at_a_state_or_a_time() {
    let text = "[[sim.faults]]\neffect = \"obstacle\"\nname = \"a hand\"\n\
                center_m = [2.7, 0.0, 0.5]\nsize_m = [0.1, 0.2, 0.3]\nyaw_deg = 90\n\
                at_state = \"ExecuteLaunch\"\nat_step = \"Carry\"\n\
                [[sim.faults]]\neffect = \"obstacle\"\ncenter_m = [1, 2, 3]\n\
                size_m = [1, 1, 1]\nat_secs = 12.5\n";
    let c = toml(text).unwrap();
    assert!(c.sim.faults.is_empty());
    assert_eq!(c.sim.obstacles.len(), 2);
    let o = &c.sim.obstacles[0];
    assert_eq!(o.scene_box.name, "a hand");
    assert_eq!(o.scene_box.size_m, Vector3::new(0.1, 0.2, 0.3));
    assert!((o.scene_box.yaw_rad - FRAC_PI_2).abs() < 1e-12);
    assert_eq!(
        o.when,
        crate::config::ObstacleWhen::State {
            state: crate::supervisor::StateId::ExecuteLaunch,
            step: Some("Carry".into()),
        }
    );
    assert_eq!(
        c.sim.obstacles[1].when,
        crate::config::ObstacleWhen::After(std::time::Duration::from_millis(12_500))
    );
    assert_eq!(c.sim.obstacles[1].scene_box.name, "obstacle");
}

#[test]
fn a_bad_obstacle_is_named_by_its_line_and_field() {
    let e = errors(
        "[[sim.faults]]\neffect = \"obstacle\"\ncenter_m = [0, 0, 0]\nsize_m = [0.1, -1, 0.1]\nat_state = \"Flying\"\n",
    );
    let all = e.join("\n");
    assert!(all.contains("sim.faults[0].size_m[1]"), "{all}");
    assert!(all.contains("no state is named \"Flying\""), "{all}");
    assert!(all.contains("c.toml:"), "{all}");
    let e =
        errors("[[sim.faults]]\neffect = \"obstacle\"\ncenter_m = [0, 0, 0]\nsize_m = [1, 1, 1]\n");
    assert!(e.join("\n").contains("needs `at_state`"), "{e:?}");
    let e = errors(
        "[[sim.faults]]\neffect = \"obstacle\"\ndevice = \"arm\"\ncenter_m = [0, 0, 0]\nsize_m = [1, 1, 1]\nat_secs = 1\n",
    );
    assert!(e.join("\n").contains("sim.faults[0].device"), "{e:?}");
    // Obstacles are the simulated world's: not with a real camera.
    let e = errors(
        "[camera]\nbackend = \"realsense\"\n[[sim.faults]]\neffect = \"obstacle\"\ncenter_m = [0, 0, 0]\nsize_m = [1, 1, 1]\nat_secs = 1\n",
    );
    assert!(e.join("\n").contains("obstacle"), "{e:?}");
}
