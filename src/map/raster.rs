//! A map straight from a scene: every voxel that shares volume with a box
//! (or reaches below the floor) by more than the touching tolerance
//! ([`mavlaunch_hal::types::scene::TOUCH_TOLERANCE_M`]) is occupied, every other voxel within the
//! scene's bounds is free, and everything outside the bounds stays unknown.
//! Planning can be tested this way before any simulated camera exists.

use mavlaunch_hal::Scene;
use mavlaunch_hal::types::scene::TOUCH_TOLERANCE_M;

use super::key::coord_to_key;
use super::occupancy::{MapError, OccupancyMap};

impl OccupancyMap {
    /// Rasterises `scene` at `resolution_m` (voxels whose centres lie within
    /// the bounds are known).
    pub fn from_scene(scene: &Scene, resolution_m: f64) -> Result<Self, MapError> {
        let mut map = OccupancyMap::new(resolution_m)?;
        let inv = map.inv_resolution();
        let half = resolution_m / 2.0;
        let range = |i: usize| -> Option<(u16, u16)> {
            // Keys whose voxel centres lie within the bounds.
            let lo = coord_to_key(scene.bounds_min_m[i] - half, inv)?;
            let hi = coord_to_key(scene.bounds_max_m[i] - half, inv)?;
            Some((lo, hi))
        };
        let (Some((x0, x1)), Some((y0, y1)), Some((z0, z1))) = (range(0), range(1), range(2))
        else {
            return Ok(map);
        };
        for z in z0..=z1 {
            for y in y0..=y1 {
                for x in x0..=x1 {
                    let key = super::key::VoxelKey::new(x, y, z);
                    let c = map.center_of(key);
                    if !scene.in_bounds(&c) {
                        continue;
                    }
                    // A voxel whose bottom face lies on the floor only touches it.
                    let below_floor = scene
                        .floor_z_m
                        .is_some_and(|f| f - (c.z - half) > TOUCH_TOLERANCE_M);
                    let solid =
                        below_floor || scene.boxes.iter().any(|b| b.overlaps_cube(&c, half));
                    map.set_state(key, solid);
                }
            }
        }
        Ok(map)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::map::{VoxelKey, VoxelState};
    use mavlaunch_hal::SceneBox;
    use nalgebra::{Point3, Vector3};

    #[test]
    fn boxes_become_occupied_and_the_rest_free() {
        let scene = Scene {
            name: "t".into(),
            bounds_min_m: Point3::new(0.0, 0.0, 0.0),
            bounds_max_m: Point3::new(1.0, 1.0, 1.0),
            floor_z_m: Some(0.1),
            boxes: vec![SceneBox {
                name: "b".into(),
                center_m: Point3::new(0.5, 0.5, 0.5),
                size_m: Vector3::new(0.2, 0.2, 0.2),
                yaw_rad: 0.0,
            }],
        };
        let m = OccupancyMap::from_scene(&scene, 0.05).unwrap();
        let st = |x: f64, y: f64, z: f64| m.state_at(&Point3::new(x, y, z));
        assert_eq!(st(0.5, 0.5, 0.5), VoxelState::Occupied);
        assert_eq!(st(0.41, 0.41, 0.41), VoxelState::Occupied);
        // The box spans [0.4, 0.6]: the voxel [0.35, 0.40) only touches it.
        assert_eq!(st(0.38, 0.5, 0.5), VoxelState::Free);
        assert_eq!(st(0.62, 0.5, 0.5), VoxelState::Free);
        assert_eq!(st(0.2, 0.2, 0.05), VoxelState::Occupied, "floor");
        assert_eq!(st(0.2, 0.2, 0.12), VoxelState::Free);
        assert_eq!(st(1.2, 0.5, 0.5), VoxelState::Unknown);
        assert_eq!(m.counts().known(), 20 * 20 * 20);
    }

    /// A length in tenths of a nanometre, read the way a scene file's
    /// decimal is (correctly rounded).
    fn decimal(units: i64) -> f64 {
        format!("{units}e-10").parse().unwrap()
    }

    /// One face moved off its voxel boundary by -1e-9, 0 or +1e-9 m.
    fn nudge() -> impl Strategy<Value = i64> {
        prop_oneof![Just(-10i64), Just(0i64), Just(10i64)]
    }

    /// Whether voxel `i` (its lower face at `i * res`) shares volume with
    /// the interval `[lo, hi]`, all in tenths of a nanometre: exact integer
    /// arithmetic, touching is not sharing.
    fn shares(i: i64, res: i64, lo: i64, hi: i64) -> bool {
        i * res < hi && (i + 1) * res > lo
    }

    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(512))]

        /// A box whose faces lie on voxel boundaries, or 1e-9 m to either
        /// side of them, claims exactly the voxels it shares volume with:
        /// a face on a boundary never claims the voxel beyond it, a face
        /// 1e-9 m past it always does. The same for the floor. Boxes turned
        /// by a multiple of 90 degrees behave as unturned ones.
        #[test]
        fn faces_on_voxel_boundaries_claim_no_neighbour(
            res_idx in 0usize..6,
            origin in prop::array::uniform3(-3000i64..3000),
            size in prop::array::uniform3(1i64..5),
            lo_nudge in prop::array::uniform3(nudge()),
            hi_nudge in prop::array::uniform3(nudge()),
            floor_at in prop::option::of((0i64..4, nudge())),
            quarter_turns in -1i32..3,
        ) {
            // 1, 2, 2.5, 5, 10 and 20 cm, in tenths of a nanometre.
            let res = [1i64, 2, 25, 5, 10, 20][res_idx] * if res_idx == 2 { 10_000_000 } else { 100_000_000 };
            let res_m = decimal(res);
            // The box's voxel span, then its faces in tenths of a nanometre.
            let lo_vox = origin;
            let lo: [i64; 3] = std::array::from_fn(|a| lo_vox[a] * res + lo_nudge[a]);
            let hi: [i64; 3] = std::array::from_fn(|a| (lo_vox[a] + size[a]) * res + hi_nudge[a]);
            // Bounds two voxels around the box, on the grid.
            let b_lo: [i64; 3] = std::array::from_fn(|a| lo_vox[a] - 2);
            let b_hi: [i64; 3] = std::array::from_fn(|a| lo_vox[a] + size[a] + 2);
            let floor = floor_at.map(|(k, n)| (b_lo[2] + k) * res + n);
            let center: [f64; 3] = std::array::from_fn(|a| decimal((lo[a] + hi[a]) / 2));
            let extent: [f64; 3] = std::array::from_fn(|a| decimal(hi[a] - lo[a]));
            let yaw_deg = 90.0 * f64::from(quarter_turns);
            // A box turned a quarter turn has its own x along the world's y.
            let size_m = if quarter_turns % 2 == 0 {
                Vector3::new(extent[0], extent[1], extent[2])
            } else {
                Vector3::new(extent[1], extent[0], extent[2])
            };
            let scene = Scene {
                name: "grid".into(),
                bounds_min_m: Point3::new(decimal(b_lo[0] * res), decimal(b_lo[1] * res), decimal(b_lo[2] * res)),
                bounds_max_m: Point3::new(decimal(b_hi[0] * res), decimal(b_hi[1] * res), decimal(b_hi[2] * res)),
                floor_z_m: floor.map(decimal),
                boxes: vec![SceneBox {
                    name: "b".into(),
                    center_m: Point3::from(center),
                    size_m,
                    yaw_rad: yaw_deg.to_radians(),
                }],
            };
            let m = OccupancyMap::from_scene(&scene, res_m).unwrap();
            let mut known = 0;
            for z in b_lo[2]..b_hi[2] {
                for y in b_lo[1]..b_hi[1] {
                    for x in b_lo[0]..b_hi[0] {
                        let v = [x, y, z];
                        let in_box = (0..3).all(|a| shares(v[a], res, lo[a], hi[a]));
                        let in_floor = floor.is_some_and(|f| z * res < f);
                        let expected = if in_box || in_floor {
                            VoxelState::Occupied
                        } else {
                            VoxelState::Free
                        };
                        let key = VoxelKey::new(
                            (x + i64::from(crate::map::KEY_CENTER)) as u16,
                            (y + i64::from(crate::map::KEY_CENTER)) as u16,
                            (z + i64::from(crate::map::KEY_CENTER)) as u16,
                        );
                        prop_assert_eq!(m.state(key), expected, "voxel {:?} at {} m", v, res_m);
                        known += 1;
                    }
                }
            }
            prop_assert_eq!(m.counts().known(), known);
        }
    }
}
