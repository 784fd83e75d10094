use super::*;

fn look(segment: usize, fraction: f64, joints: Joints) -> LookPoint {
    LookPoint {
        joints,
        segment,
        fraction,
        seen: 1,
        of: 1,
    }
}

#[test]
fn splitting_keeps_the_path_and_meets_at_the_look() {
    let w: Vec<Joints> = (0..4).map(|i| [f64::from(i); 6]).collect();
    // Halfway along segment 1.
    let (before, after) = split_at(&w, &look(1, 0.5, [1.5; 6]));
    assert_eq!(before, vec![[0.0; 6], [1.0; 6], [1.5; 6]]);
    assert_eq!(after, vec![[1.5; 6], [2.0; 6], [3.0; 6]]);
    // At waypoint 2 itself.
    let (before, after) = split_at(&w, &look(2, 0.0, [2.0; 6]));
    assert_eq!(before, vec![[0.0; 6], [1.0; 6], [2.0; 6]]);
    assert_eq!(after, vec![[2.0; 6], [3.0; 6]]);
    // At the start: nothing to carry before it.
    let (before, after) = split_at(&w, &look(0, 0.0, [0.0; 6]));
    assert_eq!(before, vec![[0.0; 6]]);
    assert_eq!(after, w);
}

#[test]
fn a_sight_line_through_the_mav_is_shadowed() {
    let mav = Pose::identity();
    let size = Vector3::new(0.2, 0.2, 0.05);
    let (a, b) = (Point3::new(-1.0, 0.0, 0.0), Point3::new(1.0, 0.0, 0.0));
    assert!(crosses_mav(&mav, &size, &a, &b));
    // Passing above it, and stopping short of it.
    let above = Point3::new(1.0, 0.0, 0.1);
    assert!(!crosses_mav(
        &mav,
        &size,
        &Point3::new(-1.0, 0.0, 0.1),
        &above
    ));
    assert!(!crosses_mav(&mav, &size, &a, &Point3::new(-0.2, 0.0, 0.0)));
    // Along an axis the segment does not move on.
    assert!(!crosses_mav(
        &mav,
        &size,
        &Point3::new(0.0, 0.5, -1.0),
        &Point3::new(0.0, 0.5, 1.0)
    ));
}
