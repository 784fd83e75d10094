//! `mavlaunch kin`: the arm's forward and inverse kinematics.
//!
//! - `kin fk Q1 … Q6` prints `{"flange": M, "gripper": M}`, each `M` a 4×4
//!   homogeneous matrix (row-major, metres) in the arm's base frame; the
//!   gripper is `flange · flange_from_gripper`.
//! - `kin ik --pose "16 numbers"` takes the flange pose in the same form
//!   (whitespace, commas and brackets separate the numbers, so fk's
//!   `flange` matrix can be passed back as it is) and prints
//!   `{"solutions": [[q1, …, q6], …]}`, nearest the seed (`--seed`, else
//!   zeros) first, within the carrier's joint limits.
//!
//! Angles are radians, or degrees with `--deg` (in and out). The arm and
//! gripper are the built-in carrier's, or `--carrier FILE`'s; `--model`
//! swaps the built-in carrier's arm model (it conflicts with `--carrier`).
//!
//! Exit status: 0 with a result on stdout; 1 when the pose has no solution
//! (unreachable, or only outside the joint limits), with the reason on
//! stderr; 2 for bad input: arguments (clap's usage errors), a non-finite
//! angle, a pose matrix that is not rigid, an invalid carrier file.

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, anyhow};
use clap::{Args, Subcommand};
use mavlaunch::config::{self, ArmModel, Carrier};
use mavlaunch_hal::Pose;
use mavlaunch_hal::models::kinematics::{ArmKinematics, Joints};
use nalgebra::{Matrix3, Matrix4, Rotation3, Translation3, UnitQuaternion};

use super::out::{BAD_INPUT, errln};

/// Largest deviation of a pose matrix from a rigid transform.
const RIGID_TOLERANCE: f64 = 1e-6;

#[derive(Debug, Args)]
pub struct KinArgs {
    #[command(subcommand)]
    command: KinCommand,
}

#[derive(Debug, Subcommand)]
enum KinCommand {
    /// Forward kinematics: the flange and gripper poses of joint angles.
    Fk(FkArgs),
    /// Inverse kinematics: every joint configuration putting the flange at a pose.
    Ik(IkArgs),
}

#[derive(Debug, Args)]
struct ArmArgs {
    /// Arm model of the built-in carrier: ur3e, ur5e, ur10e or ur16e.
    #[arg(long, value_name = "MODEL", conflicts_with = "carrier")]
    model: Option<ArmModel>,
    /// Carrier file (TOML or YAML): its arm (model, DH, joint limits) and
    /// gripper; the built-in carrier without it.
    #[arg(long, value_name = "FILE")]
    carrier: Option<PathBuf>,
    /// Angles in degrees, in and out, instead of radians.
    #[arg(long)]
    deg: bool,
}

#[derive(Debug, Args)]
struct FkArgs {
    #[command(flatten)]
    arm: ArmArgs,
    /// The six joint angles, base first.
    #[arg(
        value_names = ["Q1", "Q2", "Q3", "Q4", "Q5", "Q6"],
        num_args = 6,
        required = true,
        allow_negative_numbers = true
    )]
    joints: Vec<f64>,
}

#[derive(Debug, Args)]
struct IkArgs {
    #[command(flatten)]
    arm: ArmArgs,
    /// The flange pose in the arm's base frame: a 4×4 homogeneous matrix,
    /// 16 numbers row by row, separated by spaces, commas or brackets (fk's
    /// `flange` matrix as it is printed).
    #[arg(long, value_name = "MATRIX", allow_hyphen_values = true)]
    pose: String,
    /// Joint angles to sort the solutions by (nearest first) and to keep
    /// wrist 3 at when the wrist is singular; zeros without it.
    #[arg(
        long,
        value_names = ["Q1", "Q2", "Q3", "Q4", "Q5", "Q6"],
        num_args = 6,
        allow_negative_numbers = true
    )]
    seed: Option<Vec<f64>>,
}

/// Why a command produced no result.
enum Failure {
    /// The input is wrong; already explained on stderr.
    Input,
    /// The input is fine but has no answer (or output failed).
    Error(anyhow::Error),
}

impl From<anyhow::Error> for Failure {
    fn from(e: anyhow::Error) -> Self {
        Failure::Error(e)
    }
}

pub fn run(args: &KinArgs) -> anyhow::Result<ExitCode> {
    let result = match &args.command {
        KinCommand::Fk(fk_args) => fk(fk_args),
        KinCommand::Ik(ik_args) => ik(ik_args),
    };
    let json = match result {
        Ok(json) => json,
        Err(Failure::Input) => return Ok(ExitCode::from(BAD_INPUT)),
        Err(Failure::Error(e)) => return Err(e),
    };
    let mut out = super::out::stdout();
    writeln!(out, "{json}")
        .and_then(|()| out.flush())
        .context("cannot write the result")?;
    Ok(ExitCode::SUCCESS)
}

/// Reports bad input once, on stderr.
fn bad_input(message: impl std::fmt::Display) -> Failure {
    errln!("mavlaunch: error: {message}");
    Failure::Input
}

fn fk(args: &FkArgs) -> Result<serde_json::Value, Failure> {
    let carrier = carrier(&args.arm)?;
    let q = joints("joint angles", &args.joints, args.arm.deg)?;
    let kin = carrier.arm_kinematics();
    let base_from_flange = kin.base_from_flange(&q);
    let base_from_gripper = kin.base_from_tool(&q);
    Ok(serde_json::json!({
        "flange": rows(&base_from_flange),
        "gripper": rows(&base_from_gripper),
    }))
}

fn ik(args: &IkArgs) -> Result<serde_json::Value, Failure> {
    let carrier = carrier(&args.arm)?;
    let base_from_flange = parse_pose(&args.pose).map_err(|e| bad_input(format!("--pose: {e}")))?;
    let seed = match &args.seed {
        Some(seed) => Some(joints("--seed", seed, args.arm.deg)?),
        None => None,
    };
    let kin: ArmKinematics = carrier.arm_kinematics();
    let solutions = kin
        .ik_flange(&base_from_flange, seed.as_ref())
        .map_err(|e| anyhow!(e).context("no IK solution"))?;
    let solutions: Vec<Vec<f64>> = solutions
        .iter()
        .map(|q| {
            q.iter()
                .map(|v| if args.arm.deg { v.to_degrees() } else { *v })
                .collect()
        })
        .collect();
    Ok(serde_json::json!({ "solutions": solutions }))
}

/// The built-in carrier (with `--model`'s arm), or `--carrier`'s.
fn carrier(args: &ArmArgs) -> Result<Carrier, Failure> {
    let Some(path) = &args.carrier else {
        let mut carrier = Carrier::builtin();
        if let Some(model) = args.model {
            carrier.arm.model = model;
            carrier.arm.dh = model.dh();
            carrier.arm.max_velocity_rad_s = model.max_velocity_rad_s();
        }
        return Ok(carrier);
    };
    config::load_carrier(path).map_err(|errors| {
        for e in &errors {
            errln!("{e}");
        }
        Failure::Input
    })
}

/// Six finite angles, in radians.
fn joints(what: &str, values: &[f64], deg: bool) -> Result<Joints, Failure> {
    let Ok(q) = <Joints>::try_from(values) else {
        return Err(bad_input(format!(
            "{what}: need 6 angles, got {}",
            values.len()
        )));
    };
    if let Some(v) = q.iter().find(|v| !v.is_finite()) {
        return Err(bad_input(format!("{what}: {v} is not a finite angle")));
    }
    Ok(if deg { q.map(f64::to_radians) } else { q })
}

/// A pose as four rows of four numbers.
fn rows(pose: &Pose) -> Vec<[f64; 4]> {
    let m = pose.to_homogeneous();
    (0..4)
        .map(|r| [m[(r, 0)], m[(r, 1)], m[(r, 2)], m[(r, 3)]])
        .collect()
}

/// A rigid transform from 16 numbers, row-major: the last row `0 0 0 1`,
/// the rotation orthonormal with determinant +1, both within 1e-6.
fn parse_pose(text: &str) -> Result<Pose, String> {
    let tokens: Vec<&str> = text
        .split(|c: char| c.is_whitespace() || matches!(c, ',' | '[' | ']'))
        .filter(|t| !t.is_empty())
        .collect();
    if tokens.len() != 16 {
        return Err(format!(
            "need 16 numbers (a 4x4 matrix, row by row), got {}",
            tokens.len()
        ));
    }
    let mut values = [0.0; 16];
    for (value, token) in values.iter_mut().zip(&tokens) {
        *value = match token.parse::<f64>() {
            Ok(v) if v.is_finite() => v,
            _ => return Err(format!("{token:?} is not a finite number")),
        };
    }
    let m = Matrix4::from_row_slice(&values);
    let last = [m[(3, 0)], m[(3, 1)], m[(3, 2)], m[(3, 3)]];
    let expected = [0.0, 0.0, 0.0, 1.0];
    if last
        .iter()
        .zip(expected)
        .any(|(v, e)| (v - e).abs() > RIGID_TOLERANCE)
    {
        return Err(format!(
            "not a rigid transform: the last row must be 0 0 0 1, got {} {} {} {}",
            last[0], last[1], last[2], last[3]
        ));
    }
    let r: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).into_owned();
    let deviation = (r.transpose() * r - Matrix3::identity()).abs().max();
    if deviation > RIGID_TOLERANCE {
        return Err(format!(
            "not a rigid transform: the rotation part is not orthonormal \
             (R^T R differs from I by up to {deviation:.3e})"
        ));
    }
    if r.determinant() < 0.0 {
        return Err("not a rigid transform: the rotation part is a reflection".to_owned());
    }
    // Within 1e-6 of a rotation: its quaternion, normalised, is a rotation
    // that close (and exact for an exactly orthonormal matrix).
    let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    Ok(Pose::from_parts(
        Translation3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]),
        UnitQuaternion::new_normalize(q.into_inner()),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn poses_parse_in_any_separator_and_must_be_rigid() {
        let identity = "1 0 0 0  0 1 0 0  0 0 1 0  0 0 0 1";
        assert_eq!(parse_pose(identity), Ok(Pose::identity()));
        let Ok(p) = parse_pose("[[0,-1,0,0.5],[1,0,0,-0.25],[0,0,1,1],[0,0,0,1]]") else {
            panic!("rigid")
        };
        assert!((p.translation.vector - nalgebra::Vector3::new(0.5, -0.25, 1.0)).norm() < 1e-15);
        assert!((p.rotation.angle() - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert_eq!(
            parse_pose("1 0 0"),
            Err("need 16 numbers (a 4x4 matrix, row by row), got 3".to_owned())
        );
        assert_eq!(
            parse_pose("1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 x"),
            Err("\"x\" is not a finite number".to_owned())
        );
        assert_eq!(
            parse_pose("1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 inf"),
            Err("\"inf\" is not a finite number".to_owned())
        );
        let Err(e) = parse_pose("1 0 0 0 0 1 0 0 0 0 1 0 0 0 1 1") else {
            panic!("not rigid")
        };
        assert!(
            e.contains("the last row must be 0 0 0 1, got 0 0 1 1"),
            "{e}"
        );
        let Err(e) = parse_pose("2 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1") else {
            panic!("not rigid")
        };
        assert!(
            e.contains("not orthonormal (R^T R differs from I by up to 3.000e0)"),
            "{e}"
        );
        let Err(e) = parse_pose("-1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1") else {
            panic!("not rigid")
        };
        assert!(e.contains("a reflection"), "{e}");
        // Within the tolerance: accepted, and made exactly rigid.
        let Ok(p) = parse_pose("1 5e-7 0 0 -5e-7 1 0 0 0 0 1 0 0 0 0 1") else {
            panic!("rigid enough")
        };
        let r = p.rotation.to_rotation_matrix().into_inner();
        let deviation = (r.transpose() * r - Matrix3::identity()).abs().max();
        assert!(deviation < 1e-15, "{deviation}");
        assert!((r[(0, 1)] - 5e-7).abs() < 1e-6, "{r}");
    }
}
