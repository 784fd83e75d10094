use super::*;

#[test]
fn covering_spheres_contain_the_box() {
    let pose = Isometry3::translation(0.1, 0.2, 0.3);
    let half = Vector3::new(0.059, 0.056, 0.03);
    let spheres = spheres_covering_box(&pose, half, 0.06);
    assert_eq!(spheres.len(), 4, "2 x 2 x 1 cells");
    // Every corner and face centre is inside some sphere.
    for sx in [-1.0, 0.0, 1.0] {
        for sy in [-1.0, 0.0, 1.0] {
            for sz in [-1.0, 0.0, 1.0] {
                let p = pose * Point3::new(sx * half.x, sy * half.y, sz * half.z);
                assert!(
                    spheres
                        .iter()
                        .any(|s| (s.center - p).norm() <= s.radius_m + 1e-12),
                    "{p:?}"
                );
            }
        }
    }
}

#[test]
fn self_pairs_skip_neighbours_and_the_tool_assembly() {
    let g = RobotGeometry::ur5e_2f140();
    let tool = ToolSetup {
        gripper: GripperState::Closed,
        mav: Some((Pose::identity(), Vector3::new(0.098, 0.0925, 0.041))),
    };
    let bodies = robot_bodies(&g, &Pose::identity(), &tool);
    let pairs = self_collision_pairs(&bodies);
    let idx = |p: Part| bodies.iter().position(|b| b.part == p).unwrap();
    assert!(pairs.contains(&(idx(Part::Link(0)), idx(Part::Link(2)))));
    assert!(!pairs.contains(&(idx(Part::Link(2)), idx(Part::Link(3)))));
    assert!(pairs.contains(&(idx(Part::Link(1)), idx(Part::Mav))));
    assert!(!pairs.contains(&(idx(Part::Link(5)), idx(Part::Gripper))));
    assert!(!pairs.contains(&(idx(Part::Gripper), idx(Part::Mav))));
}

/// The UR5e + 2F-140 spheres as they were written out by hand before the
/// layout followed the DH table: the model must not have moved.
fn hand_written_ur5e_links() -> Vec<Body> {
    let upper: Vec<Sphere> = (0..=6)
        .map(|i| Sphere::new(0.425 * f64::from(i) / 6.0, 0.0, 0.138, 0.065))
        .chain([
            Sphere::new(0.0, 0.0, 0.07, 0.07),
            Sphere::new(0.0, 0.0, 0.0, 0.065),
        ])
        .collect();
    let fore: Vec<Sphere> = (0..=6)
        .map(|i| Sphere::new(0.392 * f64::from(i) / 6.0, 0.0, 0.01, 0.055))
        .chain([
            Sphere::new(0.0, 0.0, 0.07, 0.05),
            Sphere::new(0.0, 0.0, 0.125, 0.05),
        ])
        .collect();
    let body = |i: u8, spheres: Vec<Sphere>| Body {
        part: Part::Link(i),
        frame: usize::from(i),
        spheres,
    };
    vec![
        body(
            0,
            vec![
                Sphere::new(0.0, 0.0, 0.05, 0.08),
                Sphere::new(0.0, 0.0, 0.13, 0.075),
            ],
        ),
        body(
            1,
            vec![
                Sphere::new(0.0, 0.0, 0.0, 0.075),
                Sphere::new(0.0, 0.0, 0.07, 0.075),
                Sphere::new(0.0, 0.0, 0.14, 0.075),
            ],
        ),
        body(2, upper),
        body(3, fore),
        body(
            4,
            vec![
                Sphere::new(0.0, 0.0, 0.0, 0.05),
                Sphere::new(0.0, 0.0, 0.05, 0.05),
            ],
        ),
        body(
            5,
            vec![
                Sphere::new(0.0, 0.0, 0.0, 0.05),
                Sphere::new(0.0, 0.0, 0.05, 0.048),
            ],
        ),
    ]
}

fn hand_written_fingers(y: f64) -> Vec<Sphere> {
    let column = |y: f64| -> Vec<Sphere> {
        [0.15, 0.18, 0.21]
            .into_iter()
            .map(|z| Sphere::new(0.0, y, z, 0.025))
            .collect()
    };
    [column(-y), column(y)].concat()
}

/// Bitwise equality of sphere lists (`==` would let -0.0 pass for 0.0).
fn same_bits(a: &[Sphere], b: &[Sphere]) -> bool {
    let bits = |s: &Sphere| [s.center.x, s.center.y, s.center.z, s.radius_m].map(f64::to_bits);
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| bits(x) == bits(y))
}

#[test]
fn the_ur5e_model_is_the_hand_written_one_exactly() {
    let g = RobotGeometry::ur5e_2f140();
    let expected = hand_written_ur5e_links();
    assert_eq!(g.links.len(), expected.len());
    for (got, want) in g.links.iter().zip(&expected) {
        assert_eq!((got.part, got.frame), (want.part, want.frame));
        assert!(same_bits(&got.spheres, &want.spheres), "{got:?}");
    }
    // Open: the inner faces at half the 0.14 m stroke.
    assert!(same_bits(
        &g.fingers_open,
        &hand_written_fingers(0.07 + 0.025)
    ));
    assert!(same_bits(&g.fingers_closed, &hand_written_fingers(0.05)));
    assert_eq!(g.camera_radius_m, 0.04);
    assert_eq!(g.mav_margin_m, 0.01);
    assert_eq!(RobotGeometry::for_arm(&DhParams::ur5e(), 1.0, 0.0), g);
}

#[test]
fn the_builtin_carrier_is_the_ur5e_model_plus_the_dock_plate() {
    let carrier = Carrier::builtin();
    let g = RobotGeometry::from_carrier(&carrier);
    let ur5e = RobotGeometry::ur5e_2f140();
    assert_eq!(g.links, ur5e.links);
    assert_eq!(g.gripper_body, ur5e.gripper_body);
    assert!(same_bits(&g.fingers_open, &ur5e.fingers_open));
    assert!(same_bits(&g.fingers_closed, &ur5e.fingers_closed));
    assert_eq!(g.camera_radius_m, ur5e.camera_radius_m);
    assert_eq!(g.mav_margin_m, ur5e.mav_margin_m);
    // Chassis and mast, then the plate: its top face half the Tello's
    // 41 mm below the dock pose (-0.25, 0, 0.47).
    assert_eq!(g.carrier_boxes.len(), 3);
    assert_eq!(g.carrier_boxes[..2], ur5e.carrier_boxes[..]);
    let plate = g.carrier_boxes[2];
    // The dock faces left (yaw 90°): the square plate keeps its extents.
    assert!((plate.half_extents_m - Vector3::new(0.075, 0.075, 0.01)).norm() < 1e-12);
    assert!((plate.center_in_base - Point3::new(-0.25, 0.0, 0.47 - 0.0205 - 0.01)).norm() < 1e-12);
    let top_m = plate.center_in_base.z + plate.half_extents_m.z;
    assert!((top_m - (0.47 - carrier.mav.size_m.z / 2.0)).abs() < 1e-12);
}

/// The link body `i` of `g`.
fn link(g: &RobotGeometry, i: u8) -> &Body {
    let Some(body) = g.links.iter().find(|b| b.part == Part::Link(i)) else {
        panic!("link {i}")
    };
    body
}

/// The spheres of a chain along x (at the chain's height), in order.
fn chain(body: &Body, z_m: f64) -> Vec<Sphere> {
    body.spheres
        .iter()
        .filter(|s| s.center.z == z_m && s.center.y == 0.0)
        .copied()
        .collect()
}

#[test]
fn a_ur10e_gets_the_layout_stretched_to_its_links() {
    let dh = DhParams::ur10e();
    let g = RobotGeometry::for_arm(&dh, 1.0, 0.0);
    let k4 = dh.d_m[3] / 0.1333;
    // The upper-arm chain runs from the elbow to the shoulder, |a2|.
    let upper = chain(link(&g, 2), 0.138 * k4);
    assert_eq!(upper.first().map(|s| s.center.x), Some(0.0));
    let upper_span_m = upper.last().map_or(0.0, |s| s.center.x);
    assert!(
        (upper_span_m - dh.a_m[1].abs()).abs() < 1e-12,
        "{upper_span_m}"
    );
    // Resampled, never sparser than the UR5e's 0.425 / 6.
    assert_eq!(upper.len(), 10);
    for pair in upper.windows(2) {
        let gap = pair[1].center.x - pair[0].center.x;
        assert!(gap > 0.0 && gap <= 0.425 / 6.0 + 1e-12, "{gap}");
    }
    // The forearm chain spans |a3| as the UR5e's spans its 0.392 of 0.3922.
    let fore = chain(link(&g, 3), 0.01 * k4);
    let fore_span_m = fore.last().map_or(0.0, |s| s.center.x);
    assert!((fore_span_m - 0.392 / 0.3922 * dh.a_m[2].abs()).abs() < 1e-12);
    assert!(
        fore.windows(2)
            .all(|p| p[1].center.x - p[0].center.x <= 0.392 / 6.0 + 1e-12)
    );
    // Housings follow d1 and d4; radii stay the UR5e's at scale 1.
    let base = &link(&g, 0).spheres;
    assert!((base[1].center.z - 0.13 * dh.d_m[0] / 0.1625).abs() < 1e-12);
    assert!((link(&g, 1).spheres[2].center.z - 0.14 * k4).abs() < 1e-12);
    assert!(upper.iter().all(|s| s.radius_m == 0.065));

    // In the arm: the chain's far end is the shoulder, at every pose.
    let kin = mavlaunch_hal::models::kinematics::ArmKinematics::new(
        dh,
        mavlaunch_hal::models::kinematics::JointLimits::ur_default(),
        Pose::identity(),
    );
    for q in [[0.0; 6], [0.3, -1.2, 1.9, -0.4, 1.1, 0.2]] {
        let frames = kin.link_frames(&q);
        let far_end = frames[2] * Point3::new(upper_span_m, 0.0, 0.0);
        let shoulder = frames[1] * Point3::origin();
        assert!((far_end - shoulder).norm() < 1e-9, "{q:?}");
    }
}

#[test]
fn link_scale_and_margin_grow_every_link_radius() {
    let plain = RobotGeometry::for_arm(&DhParams::ur10e(), 1.0, 0.0);
    let grown = RobotGeometry::for_arm(&DhParams::ur10e(), 1.5, 0.02);
    for (p, g) in plain.links.iter().zip(&grown.links) {
        assert_eq!(p.spheres.len(), g.spheres.len());
        for (a, b) in p.spheres.iter().zip(&g.spheres) {
            assert_eq!(a.center, b.center, "positions follow the DH table only");
            assert!((b.radius_m - (a.radius_m * 1.5 + 0.02)).abs() < 1e-15);
        }
    }
    // The tool is not an arm link.
    assert_eq!(grown.gripper_body, plain.gripper_body);
    assert_eq!(grown.fingers_open, plain.fingers_open);
}

#[test]
fn the_carrier_file_sizes_gripper_camera_mav_and_body() {
    let mut carrier = Carrier::builtin();
    carrier.gripper.stroke_m = 0.085;
    carrier.collision.gripper_length_m = 0.3;
    carrier.collision.camera_radius_m = 0.06;
    carrier.collision.mav_margin_m = 0.02;
    carrier.collision.carrier_boxes = vec![CarrierBox {
        center_in_base: Point3::new(0.1, 0.0, 0.3),
        size_m: Vector3::new(1.0, 0.8, 0.6),
    }];
    let g = RobotGeometry::from_carrier(&carrier);
    // Fingers from their roots to 0.02 m inside the 0.3 m tip, at most
    // 0.03 m apart; open with the inner faces at half the stroke.
    let column: Vec<f64> = g
        .fingers_open
        .iter()
        .filter(|s| s.center.y > 0.0)
        .map(|s| s.center.z)
        .collect();
    assert_eq!(column.first(), Some(&0.15));
    assert!(column.last().is_some_and(|z| (z - 0.28).abs() < 1e-12));
    assert!(column.windows(2).all(|p| p[1] - p[0] <= 0.03 + 1e-12));
    assert!(
        g.fingers_open
            .iter()
            .all(|s| (s.center.y.abs() - 0.0675).abs() < 1e-12)
    );
    assert!(g.fingers_closed.iter().all(|s| s.center.y.abs() == 0.05));
    assert_eq!(g.camera_radius_m, 0.06);
    assert_eq!(g.mav_margin_m, 0.02);
    // The file's box, and the dock plate still.
    assert_eq!(g.carrier_boxes.len(), 2);
    assert_eq!(
        g.carrier_boxes[0].half_extents_m,
        Vector3::new(0.5, 0.4, 0.3)
    );
    assert_eq!(
        g.carrier_boxes[1],
        dock_plate(&carrier.mav.base_from_dock, carrier.mav.size_m.z)
    );
    carrier.collision.dock_plate = false;
    assert_eq!(RobotGeometry::from_carrier(&carrier).carrier_boxes.len(), 1);
}

#[test]
fn a_turned_dock_gets_the_box_around_its_plate() {
    let base_from_dock =
        mavlaunch_hal::pose_from_xyz_rpy([0.0, 0.0, 0.5], 0.0, 0.0, std::f64::consts::FRAC_PI_4);
    let plate = dock_plate(&base_from_dock, 0.04);
    let h = 0.075 * std::f64::consts::SQRT_2;
    assert!((plate.half_extents_m - Vector3::new(h, h, 0.01)).norm() < 1e-12);
    assert!((plate.center_in_base - Point3::new(0.0, 0.0, 0.5 - 0.02 - 0.01)).norm() < 1e-12);
}
