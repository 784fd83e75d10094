//! What the arm, the gripper and the carried MAV occupy, as spheres fixed in
//! the arm's link frames, and what the carrier body occupies, as boxes.
//!
//! Spheres are the planner's currency (as in VAMP): a sphere against a voxel
//! grid or another sphere is a handful of flops. The defaults cover a UR5e,
//! a Robotiq 2F-140 and a Tello conservatively. Other UR arms get the UR5e
//! layout stretched to their DH lengths, and the carrier file's
//! `[collision]` table sizes the rest ([`RobotGeometry::from_carrier`]).

use nalgebra::{Isometry3, Point3, Vector3};

use mavlaunch_hal::Pose;
use mavlaunch_hal::models::kinematics::DhParams;

use crate::config::{Carrier, CarrierBox};

/// A sphere, centre in the frame that owns it, radius in metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sphere {
    pub center: Point3<f64>,
    pub radius_m: f64,
}

impl Sphere {
    pub const fn new(x: f64, y: f64, z: f64, radius_m: f64) -> Self {
        Self {
            center: Point3::new(x, y, z),
            radius_m,
        }
    }
}

/// Which part of the robot a body is, for reports and self-collision rules.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Part {
    /// Arm link `i` (0 = the base housing, 1..=6 after joint i).
    Link(u8),
    Gripper,
    Camera,
    Mav,
}

/// Spheres rigidly attached to one arm frame (0 = arm base, i = DH frame
/// after joint i, 6 = flange).
#[derive(Debug, Clone, PartialEq)]
pub struct Body {
    pub part: Part,
    pub frame: usize,
    pub spheres: Vec<Sphere>,
}

/// An axis-aligned box in the carrier base frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BaseBox {
    pub center_in_base: Point3<f64>,
    pub half_extents_m: Vector3<f64>,
}

/// Whether the gripper's fingers are open (launch, approach) or closed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GripperState {
    Open,
    Closed,
}

/// Sizes of the robot's collision model. Defaults cover a UR5e with a
/// Robotiq 2F-140 and an L515 on the wrist.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotGeometry {
    /// Arm links (frames 0..=5), independent of the tool.
    pub links: Vec<Body>,
    /// Gripper body (frame 6) without fingers, in the flange frame.
    pub gripper_body: Vec<Sphere>,
    /// Finger spheres in the flange frame, open and closed.
    pub fingers_open: Vec<Sphere>,
    pub fingers_closed: Vec<Sphere>,
    /// The camera housing, centred on the camera frame.
    pub camera_radius_m: f64,
    /// Margin added around the MAV body box when it is attached.
    pub mav_margin_m: f64,
    /// The carrier's own body, in the base frame.
    pub carrier_boxes: Vec<BaseBox>,
}

/// The UR5e's DH lengths the sphere layout is drawn for (UR's table):
/// `d1`, the upper arm `|a2|`, the forearm `|a3|`, `d4`, `d5`, `d6`.
const UR5E_D1_M: f64 = 0.1625;
const UR5E_UPPER_ARM_M: f64 = 0.425;
const UR5E_FOREARM_M: f64 = 0.3922;
const UR5E_D4_M: f64 = 0.1333;
const UR5E_D5_M: f64 = 0.0997;
const UR5E_D6_M: f64 = 0.0996;
/// On the UR5e the forearm's spheres run from wrist 1 to 0.392 m, just
/// short of the elbow (its housing sphere covers the rest).
const UR5E_FOREARM_CHAIN_M: f64 = 0.392;
/// Sphere intervals along the UR5e's upper arm and forearm; longer links
/// get more, so the spheres are never further apart than on the UR5e.
const UR5E_CHAIN_INTERVALS: f64 = 6.0;
/// Most sphere intervals along one link (a 2 m link needs 31).
const MAX_CHAIN_INTERVALS: f64 = 64.0;

/// The 2F-140 as its spheres see it: fingertips 0.23 m from the flange,
/// finger spheres from their roots (0.15 m, just beyond the gripper body)
/// to 0.02 m inside the tip, at most 0.03 m apart; open, the fingers' inner
/// faces stand half the stroke off the axis (the pads' real opening, which a
/// released MAV falls through), closed, the sphere centres stand 0.05 m off
/// the axis (on the grasped MAV).
const GRIPPER_2F140_LENGTH_M: f64 = 0.23;
const GRIPPER_2F140_STROKE_M: f64 = 0.14;
const FINGER_ROOT_M: f64 = 0.15;
const FINGER_TIP_2F140_M: f64 = 0.21;
const FINGER_PITCH_M: f64 = 0.03;
const FINGER_RADIUS_M: f64 = 0.025;
const FINGER_CLOSED_OFFSET_M: f64 = 0.05;
/// Most sphere intervals along one finger (a 0.6 m gripper needs 15).
const MAX_FINGER_INTERVALS: f64 = 32.0;

/// The MAV's dock plate: 0.15 x 0.15 x 0.02 m, its top face under the
/// docked MAV's bottom.
const DOCK_PLATE_HALF_EXTENTS_M: Vector3<f64> = Vector3::new(0.075, 0.075, 0.01);

/// `ceil(length / pitch)` intervals, at least `min` and at most `max`
/// (a hair of slack keeps `0.06 / 0.03` at 2).
fn intervals(length_m: f64, pitch_m: f64, min: f64, max: f64) -> u32 {
    let n = (length_m.abs() / pitch_m - 1e-9).ceil();
    if n.is_finite() {
        n.clamp(min, max) as u32
    } else {
        min as u32
    }
}

/// Spheres from `x = 0` to `x = length_m` (signed) at height `z_m`, evenly,
/// at most `pitch_m` apart and never fewer than `min_intervals` intervals.
fn chain_along_x(
    length_m: f64,
    pitch_m: f64,
    min_intervals: f64,
    z_m: f64,
    radius_m: f64,
) -> Vec<Sphere> {
    let n = intervals(length_m, pitch_m, min_intervals, MAX_CHAIN_INTERVALS);
    (0..=n)
        .map(|i| Sphere::new(length_m * f64::from(i) / f64::from(n), 0.0, z_m, radius_m))
        .collect()
}

/// The arm's link spheres for `dh`: the UR5e layout with every position
/// stretched along its link to `dh`'s lengths (the base housing to `d1`;
/// the shoulder and elbow housings, the upper arm's offset and the wrist-1
/// housing to `d4`; the wrist housings to `d5` and `d6`; the upper-arm and
/// forearm chains to `a2` and `a3`, resampled so that spheres stay as
/// close as on the UR5e), every radius times `scale` plus `margin_m`.
fn arm_links(dh: &DhParams, scale: f64, margin_m: f64) -> Vec<Body> {
    let r = |radius_m: f64| radius_m * scale + margin_m;
    let k1 = dh.d_m[0] / UR5E_D1_M;
    let k4 = dh.d_m[3] / UR5E_D4_M;
    let k5 = dh.d_m[4] / UR5E_D5_M;
    let k6 = dh.d_m[5] / UR5E_D6_M;
    // In DH frame 2 (elbow) the upper arm runs from the elbow (x = 0) to
    // the shoulder (x = -a2), offset along the joint axis; in frame 3 the
    // forearm runs from wrist 1 (x = 0) to the elbow (x = -a3). Radii
    // include the joint housings.
    let upper_pitch_m = UR5E_UPPER_ARM_M / UR5E_CHAIN_INTERVALS;
    let mut upper = chain_along_x(
        -dh.a_m[1],
        upper_pitch_m,
        UR5E_CHAIN_INTERVALS,
        0.138 * k4,
        r(0.065),
    );
    upper.extend([
        Sphere::new(0.0, 0.0, 0.07 * k4, r(0.07)),
        Sphere::new(0.0, 0.0, 0.0, r(0.065)),
    ]);
    let fore_m = UR5E_FOREARM_CHAIN_M * (-dh.a_m[2] / UR5E_FOREARM_M);
    let fore_pitch_m = UR5E_FOREARM_CHAIN_M / UR5E_CHAIN_INTERVALS;
    let mut fore = chain_along_x(
        fore_m,
        fore_pitch_m,
        UR5E_CHAIN_INTERVALS,
        0.01 * k4,
        r(0.055),
    );
    fore.extend([
        Sphere::new(0.0, 0.0, 0.07 * k4, r(0.05)),
        Sphere::new(0.0, 0.0, 0.125 * k4, r(0.05)),
    ]);
    let body = |i: u8, spheres: Vec<Sphere>| Body {
        part: Part::Link(i),
        frame: usize::from(i),
        spheres,
    };
    vec![
        body(
            0,
            vec![
                Sphere::new(0.0, 0.0, 0.05 * k1, r(0.08)),
                Sphere::new(0.0, 0.0, 0.13 * k1, r(0.075)),
            ],
        ),
        body(
            1,
            vec![
                Sphere::new(0.0, 0.0, 0.0, r(0.075)),
                Sphere::new(0.0, 0.0, 0.07 * k4, r(0.075)),
                Sphere::new(0.0, 0.0, 0.14 * k4, r(0.075)),
            ],
        ),
        body(2, upper),
        body(3, fore),
        body(
            4,
            vec![
                Sphere::new(0.0, 0.0, 0.0, r(0.05)),
                Sphere::new(0.0, 0.0, 0.05 * k5, r(0.05)),
            ],
        ),
        body(
            5,
            vec![
                Sphere::new(0.0, 0.0, 0.0, r(0.05)),
                Sphere::new(0.0, 0.0, 0.05 * k6, r(0.048)),
            ],
        ),
    ]
}

/// The 2F-140's finger spheres, open and closed, for fingertips
/// `length_m` from the flange and an opening of `stroke_m`: the finger
/// columns run from their roots to as far inside the tip as on the 2F-140.
fn finger_spheres(length_m: f64, stroke_m: f64) -> (Vec<Sphere>, Vec<Sphere>) {
    let last_m = FINGER_TIP_2F140_M + (length_m - GRIPPER_2F140_LENGTH_M);
    let span_m = (last_m - FINGER_ROOT_M).max(0.0);
    let n = intervals(span_m, FINGER_PITCH_M, 1.0, MAX_FINGER_INTERVALS);
    let column = |y: f64| -> Vec<Sphere> {
        (0..=n)
            .map(|k| {
                let z = FINGER_ROOT_M + span_m * f64::from(k) / f64::from(n);
                Sphere::new(0.0, y, z, FINGER_RADIUS_M)
            })
            .collect()
    };
    let open_y = stroke_m / 2.0 + FINGER_RADIUS_M;
    (
        [column(-open_y), column(open_y)].concat(),
        [
            column(-FINGER_CLOSED_OFFSET_M),
            column(FINGER_CLOSED_OFFSET_M),
        ]
        .concat(),
    )
}

/// The plate the MAV rests on when docked, as a box of the carrier's body:
/// 0.15 x 0.15 x 0.02 m, its top face `mav_height_m / 2` below the dock
/// pose (the MAV's centre) along the dock's z axis. The box is
/// axis-aligned in the base frame, so a turned or tilted dock gets the box
/// around its plate.
pub fn dock_plate(base_from_dock: &Pose, mav_height_m: f64) -> BaseBox {
    let half = DOCK_PLATE_HALF_EXTENTS_M;
    let center_in_dock = Point3::new(0.0, 0.0, -(mav_height_m / 2.0 + half.z));
    let base_from_dock_rotation = base_from_dock.rotation.to_rotation_matrix();
    BaseBox {
        center_in_base: base_from_dock * center_in_dock,
        half_extents_m: base_from_dock_rotation.matrix().abs() * half,
    }
}

impl From<&CarrierBox> for BaseBox {
    fn from(b: &CarrierBox) -> Self {
        BaseBox {
            center_in_base: b.center_in_base,
            half_extents_m: b.size_m / 2.0,
        }
    }
}

impl RobotGeometry {
    /// A UR5e in UR's DH frames, a 2F-140 on the flange (`z` along the
    /// approach axis, fingers closing along `y`) and the paper's carrier
    /// body: a chassis 0.9 x 0.6 x 0.4 m and a mast up to the arm base.
    /// The carrier file's defaults (`config::CollisionConfig::builtin`)
    /// are these sizes.
    pub fn ur5e_2f140() -> Self {
        // 2F-140: coupling and base housing about 0.15 x 0.09 x 0.13 m,
        // fingers to about 0.23 m; 140 mm stroke.
        let gripper_body = vec![
            Sphere::new(0.0, 0.0, 0.03, 0.05),
            Sphere::new(0.0, -0.04, 0.09, 0.055),
            Sphere::new(0.0, 0.04, 0.09, 0.055),
        ];
        let (fingers_open, fingers_closed) =
            finger_spheres(GRIPPER_2F140_LENGTH_M, GRIPPER_2F140_STROKE_M);
        Self {
            links: arm_links(&DhParams::ur5e(), 1.0, 0.0),
            gripper_body,
            fingers_open,
            fingers_closed,
            camera_radius_m: 0.04,
            mav_margin_m: 0.01,
            carrier_boxes: vec![
                BaseBox {
                    center_in_base: Point3::new(0.0, 0.0, 0.2),
                    half_extents_m: Vector3::new(0.45, 0.30, 0.2),
                },
                BaseBox {
                    center_in_base: Point3::new(0.2, 0.0, 0.47),
                    half_extents_m: Vector3::new(0.08, 0.08, 0.07),
                },
            ],
        }
    }

    /// [`Self::ur5e_2f140`] with the arm's link spheres laid out for `dh`
    /// and resized: the sphere *positions* follow the DH table (the UR5e
    /// layout stretched along each link to `dh`'s `a2`, `a3` and `d`
    /// lengths, the upper-arm and forearm chains resampled to keep the
    /// UR5e's spacing), every link radius is multiplied by `link_scale`,
    /// then grown by `link_margin_m`. A UR5e at scale 1 and margin 0 gives
    /// exactly [`Self::ur5e_2f140`].
    pub fn for_arm(dh: &DhParams, link_scale: f64, link_margin_m: f64) -> Self {
        Self {
            links: arm_links(dh, link_scale, link_margin_m),
            ..Self::ur5e_2f140()
        }
    }

    /// The collision model the carrier file describes: the links laid out
    /// for `arm.dh` ([`Self::for_arm`]), the fingers reaching
    /// `collision.gripper_length_m` and opening to `gripper.stroke_m`, the
    /// camera and MAV sizes, and the carrier's body: `collision`'s boxes
    /// plus the dock plate under `mav.base_from_dock` unless
    /// `collision.dock_plate` is off.
    pub fn from_carrier(carrier: &Carrier) -> Self {
        let c = &carrier.collision;
        let (fingers_open, fingers_closed) =
            finger_spheres(c.gripper_length_m, carrier.gripper.stroke_m);
        let mut carrier_boxes: Vec<BaseBox> = c.carrier_boxes.iter().map(BaseBox::from).collect();
        if c.dock_plate {
            carrier_boxes.push(dock_plate(
                &carrier.mav.base_from_dock,
                carrier.mav.size_m.z,
            ));
        }
        Self {
            fingers_open,
            fingers_closed,
            camera_radius_m: c.camera_radius_m,
            mav_margin_m: c.mav_margin_m,
            carrier_boxes,
            ..Self::for_arm(&carrier.arm.dh, c.link_scale, c.link_margin_m)
        }
    }
}

/// Spheres covering an axis-aligned box (in its own frame, centred), with
/// cells no longer than `max_cell_m` on a side: each sphere circumscribes
/// its cell, so the union contains the box.
pub fn spheres_covering_box(
    box_from_frame: &Isometry3<f64>,
    half_extents_m: Vector3<f64>,
    max_cell_m: f64,
) -> Vec<Sphere> {
    let n = |h: f64| ((2.0 * h / max_cell_m).ceil() as usize).max(1);
    let (nx, ny, nz) = (
        n(half_extents_m.x),
        n(half_extents_m.y),
        n(half_extents_m.z),
    );
    let cell = Vector3::new(
        2.0 * half_extents_m.x / nx as f64,
        2.0 * half_extents_m.y / ny as f64,
        2.0 * half_extents_m.z / nz as f64,
    );
    let radius = cell.norm() / 2.0;
    let mut out = Vec::with_capacity(nx * ny * nz);
    for i in 0..nx {
        for j in 0..ny {
            for k in 0..nz {
                let local = Point3::new(
                    -half_extents_m.x + (i as f64 + 0.5) * cell.x,
                    -half_extents_m.y + (j as f64 + 0.5) * cell.y,
                    -half_extents_m.z + (k as f64 + 0.5) * cell.z,
                );
                out.push(Sphere {
                    center: box_from_frame * local,
                    radius_m: radius,
                });
            }
        }
    }
    out
}

/// The bodies of the whole robot for one tool state: the arm links, the
/// gripper with its fingers, the camera, and the MAV when attached.
#[derive(Debug, Clone, PartialEq)]
pub struct ToolSetup {
    pub gripper: GripperState,
    /// `flange_from_mav` and the MAV's body size when it is attached.
    pub mav: Option<(Pose, Vector3<f64>)>,
}

pub fn robot_bodies(
    geometry: &RobotGeometry,
    flange_from_camera: &Pose,
    tool: &ToolSetup,
) -> Vec<Body> {
    let mut bodies = geometry.links.clone();
    let fingers = match tool.gripper {
        GripperState::Open => &geometry.fingers_open,
        GripperState::Closed => &geometry.fingers_closed,
    };
    bodies.push(Body {
        part: Part::Gripper,
        frame: 6,
        spheres: geometry
            .gripper_body
            .iter()
            .chain(fingers.iter())
            .copied()
            .collect(),
    });
    bodies.push(Body {
        part: Part::Camera,
        frame: 6,
        spheres: vec![Sphere {
            center: flange_from_camera * Point3::origin(),
            radius_m: geometry.camera_radius_m,
        }],
    });
    if let Some((flange_from_mav, size_m)) = &tool.mav {
        let half = size_m / 2.0 + Vector3::repeat(geometry.mav_margin_m);
        bodies.push(Body {
            part: Part::Mav,
            frame: 6,
            spheres: spheres_covering_box(flange_from_mav, half, 0.06),
        });
    }
    bodies
}

/// Pairs of bodies that must not touch: links two or more joints apart,
/// and the tool bodies against links 0..=3 (the wrist links carry the tool
/// and touch it by construction).
pub fn self_collision_pairs(bodies: &[Body]) -> Vec<(usize, usize)> {
    let mut pairs = Vec::new();
    for (a, ba) in bodies.iter().enumerate() {
        for (b, bb) in bodies.iter().enumerate().skip(a + 1) {
            let check = match (ba.part, bb.part) {
                (Part::Link(i), Part::Link(j)) => i.abs_diff(j) >= 2,
                (Part::Link(i), _) | (_, Part::Link(i)) => i <= 3,
                // Gripper, camera and MAV are one rigid assembly.
                _ => false,
            };
            if check {
                pairs.push((a, b));
            }
        }
    }
    pairs
}

#[cfg(test)]
#[path = "geometry_tests.rs"]
mod tests;
