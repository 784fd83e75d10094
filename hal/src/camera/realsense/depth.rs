//! The one conversion from a z16 depth image to points in the camera's
//! optical frame, shared by the live L515 and the recording reader.

use nalgebra::Point3;

use crate::PointCloud;
use crate::device::Intrinsics;

/// librealsense's lens distortion models (`rs2_distortion`), by the names
/// its recordings write (`rs2_distortion_to_string`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Distortion {
    #[default]
    None,
    ModifiedBrownConrady,
    InverseBrownConrady,
    FTheta,
    BrownConrady,
    KannalaBrandt4,
}

impl Distortion {
    /// Every model, in `rs2_distortion`'s order.
    pub const ALL: [Distortion; 6] = [
        Distortion::None,
        Distortion::ModifiedBrownConrady,
        Distortion::InverseBrownConrady,
        Distortion::FTheta,
        Distortion::BrownConrady,
        Distortion::KannalaBrandt4,
    ];

    /// The name librealsense gives it.
    pub fn name(self) -> &'static str {
        match self {
            Distortion::None => "None",
            Distortion::ModifiedBrownConrady => "Modified Brown Conrady",
            Distortion::InverseBrownConrady => "Inverse Brown Conrady",
            Distortion::FTheta => "Ftheta",
            Distortion::BrownConrady => "Brown Conrady",
            Distortion::KannalaBrandt4 => "Kannala Brandt4",
        }
    }

    /// The model of a recording's `distortion_model` string; like
    /// librealsense, an unknown name means no distortion.
    pub fn from_name(name: &str) -> Distortion {
        Distortion::ALL
            .into_iter()
            .find(|d| d.name() == name)
            .unwrap_or(Distortion::None)
    }
}

/// The depth stream's intrinsics as librealsense holds them
/// (`rs2_intrinsics`: single precision).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DepthIntrinsics {
    pub width_px: u32,
    pub height_px: u32,
    pub fx_px: f32,
    pub fy_px: f32,
    /// The principal point, pixels from the top left pixel's centre.
    pub ppx_px: f32,
    pub ppy_px: f32,
    pub model: Distortion,
    pub coeffs: [f32; 5],
}

impl DepthIntrinsics {
    /// The pinhole part, for [`crate::device::DepthCamera::intrinsics`].
    pub fn pinhole(&self) -> Intrinsics {
        Intrinsics {
            width_px: self.width_px,
            height_px: self.height_px,
            fx_px: f64::from(self.fx_px),
            fy_px: f64::from(self.fy_px),
            cx_px: f64::from(self.ppx_px),
            cy_px: f64::from(self.ppy_px),
        }
    }

    /// Why these intrinsics cannot be turned into points, if they cannot:
    /// a focal length that is not positive and finite, a principal point
    /// that is not finite, or a distortion this conversion does not model
    /// (any model with non-zero coefficients; the L515's depth stream has
    /// none).
    ///
    /// # Errors
    /// The first rule the intrinsics break.
    pub fn check_supported(&self) -> Result<(), UnsupportedIntrinsics> {
        let finite_positive = |v: f32| v.is_finite() && v > 0.0;
        if !(finite_positive(self.fx_px) && finite_positive(self.fy_px)) {
            return Err(UnsupportedIntrinsics::FocalLength {
                fx_px: self.fx_px,
                fy_px: self.fy_px,
            });
        }
        if !(self.ppx_px.is_finite() && self.ppy_px.is_finite()) {
            return Err(UnsupportedIntrinsics::PrincipalPoint {
                ppx_px: self.ppx_px,
                ppy_px: self.ppy_px,
            });
        }
        if self.width_px == 0 || self.height_px == 0 {
            return Err(UnsupportedIntrinsics::EmptyImage {
                width_px: self.width_px,
                height_px: self.height_px,
            });
        }
        if self.model != Distortion::None && self.coeffs.iter().any(|c| *c != 0.0) {
            return Err(UnsupportedIntrinsics::Distortion {
                model: self.model.name(),
                coeffs: self.coeffs,
            });
        }
        Ok(())
    }
}

/// Why a depth stream's intrinsics cannot be deprojected.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum UnsupportedIntrinsics {
    #[error("focal lengths must be positive, got fx {fx_px} fy {fy_px}")]
    FocalLength { fx_px: f32, fy_px: f32 },
    #[error("the principal point must be finite, got ({ppx_px}, {ppy_px})")]
    PrincipalPoint { ppx_px: f32, ppy_px: f32 },
    #[error("an empty image ({width_px} × {height_px})")]
    EmptyImage { width_px: u32, height_px: u32 },
    #[error(
        "distortion model {model:?} with coefficients {coeffs:?} is not supported (only undistorted depth)"
    )]
    Distortion {
        model: &'static str,
        coeffs: [f32; 5],
    },
}

/// Precomputed per-column and per-row ray factors of one stream: the
/// deprojection `((u - ppx) / fx, (v - ppy) / fy, 1)` as librealsense's
/// `rs2_deproject_pixel_to_point` computes it for undistorted pixels, in
/// single precision.
#[derive(Debug, Clone, PartialEq)]
pub struct Deprojection {
    width: usize,
    x_of_column: Vec<f32>,
    y_of_row: Vec<f32>,
    min_range_m: f64,
    max_range_m: f64,
}

impl Deprojection {
    /// The deprojection of a stream with `intrinsics`, keeping depths
    /// within `range_m`.
    ///
    /// # Errors
    /// [`DepthIntrinsics::check_supported`]'s reason.
    pub fn new(
        intrinsics: &DepthIntrinsics,
        range_m: (f64, f64),
    ) -> Result<Self, UnsupportedIntrinsics> {
        intrinsics.check_supported()?;
        let x_of_column = (0..intrinsics.width_px)
            .map(|u| (u as f32 - intrinsics.ppx_px) / intrinsics.fx_px)
            .collect();
        let y_of_row = (0..intrinsics.height_px)
            .map(|v| (v as f32 - intrinsics.ppy_px) / intrinsics.fy_px)
            .collect();
        Ok(Self {
            width: intrinsics.width_px as usize,
            x_of_column,
            y_of_row,
            min_range_m: range_m.0,
            max_range_m: range_m.1,
        })
    }

    /// Pixels per frame.
    pub fn pixels(&self) -> usize {
        self.width * self.y_of_row.len()
    }

    /// The points of one z16 frame (row-major, `pixels()` values) whose
    /// unit is `depth_scale_m` metres, in the optical frame (x right, y
    /// down, z forward, metres), one per pixel: `depth · (x, y, 1)` with
    /// `depth = depth_scale · z16` in single precision; a zero (no
    /// return), a depth outside the range, or any depth at a scale that is
    /// not positive and finite, is NaN.
    ///
    /// A frame of the wrong size is the caller's bug: its missing pixels
    /// are NaN and extra ones are ignored.
    pub fn points(&self, z16: &[u16], depth_scale_m: f32) -> PointCloud {
        let mut points = Vec::with_capacity(self.pixels());
        self.points_into(z16, depth_scale_m, &mut points);
        PointCloud::new(points)
    }

    /// [`Deprojection::points`] into a reused buffer (cleared first).
    pub fn points_into(&self, z16: &[u16], depth_scale_m: f32, out: &mut Vec<Point3<f32>>) {
        out.clear();
        out.reserve(self.pixels());
        let nan = Point3::new(f32::NAN, f32::NAN, f32::NAN);
        let (min, max) = if depth_scale_m.is_finite() && depth_scale_m > 0.0 {
            (self.min_range_m, self.max_range_m)
        } else {
            (f64::INFINITY, f64::NEG_INFINITY)
        };
        for (v, y) in self.y_of_row.iter().enumerate() {
            let start = v * self.width;
            let row = z16.get(start..start + self.width).unwrap_or(&[]);
            for (u, x) in self.x_of_column.iter().enumerate() {
                let raw = row.get(u).copied().unwrap_or(0);
                let depth = depth_scale_m * f32::from(raw);
                let d = f64::from(depth);
                out.push(if raw == 0 || d < min || d > max {
                    nan
                } else {
                    Point3::new(depth * x, depth * y, depth)
                });
            }
        }
    }
}

/// Decodes little-endian z16 pixel bytes into `out` (cleared first); an
/// odd trailing byte is ignored.
pub fn z16_from_le_bytes(bytes: &[u8], out: &mut Vec<u16>) {
    out.clear();
    out.extend(
        bytes
            .chunks_exact(2)
            .map(|pair| u16::from_le_bytes([pair[0], pair[1]])),
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    fn intrinsics() -> DepthIntrinsics {
        DepthIntrinsics {
            width_px: 4,
            height_px: 3,
            fx_px: 2.0,
            fy_px: 4.0,
            ppx_px: 1.5,
            ppy_px: 1.0,
            model: Distortion::None,
            coeffs: [0.0; 5],
        }
    }

    #[test]
    fn pixels_become_rays_scaled_by_depth_and_no_return_is_nan() {
        let d = Deprojection::new(&intrinsics(), (0.25, 9.0)).unwrap();
        // Row 1, column 3 at 2 m; row 0, column 0 at 0.5 m; one zero, one
        // beyond the range, one short of it.
        let mut z = vec![0u16; 12];
        z[4 + 3] = 2000;
        z[0] = 500;
        z[1] = 9500;
        z[2] = 100;
        let p = d.points(&z, 0.001);
        assert_eq!(p.len(), 12);
        let at = |i: usize| p.points[i];
        assert_eq!(at(7), Point3::new(2.0 * 0.75, 0.0, 2.0));
        assert_eq!(at(0), Point3::new(0.5 * -0.75, 0.5 * -0.25, 0.5));
        for i in [1, 2, 3, 5] {
            assert!(at(i).x.is_nan(), "pixel {i}: {:?}", at(i));
        }
        // A short frame: the missing pixels are NaN.
        let short = d.points(&z[..5], 0.001);
        assert_eq!(short.len(), 12);
        assert!(short.points[11].z.is_nan());
        assert_eq!(short.points[0], at(0));
        assert!(d.points(&z, f32::NAN).points.iter().all(|p| p.x.is_nan()));
        assert!(d.points(&z, 0.0).points.iter().all(|p| p.x.is_nan()));
    }

    #[test]
    fn distortion_with_coefficients_and_bad_numbers_are_refused() {
        let mut i = intrinsics();
        i.model = Distortion::BrownConrady;
        assert!(Deprojection::new(&i, (0.0, 9.0)).is_ok());
        i.coeffs[0] = 0.1;
        let e = Deprojection::new(&i, (0.0, 9.0)).unwrap_err().to_string();
        assert!(e.contains("Brown Conrady"), "{e}");
        let mut i = intrinsics();
        i.fx_px = 0.0;
        assert!(Deprojection::new(&i, (0.0, 9.0)).is_err());
        assert_eq!(
            Distortion::from_name("Inverse Brown Conrady"),
            Distortion::InverseBrownConrady
        );
        assert_eq!(Distortion::from_name("something else"), Distortion::None);
    }

    #[test]
    fn z16_bytes_are_little_endian() {
        let mut out = Vec::new();
        z16_from_le_bytes(&[0x34, 0x12, 0xff, 0x00, 0x07], &mut out);
        assert_eq!(out, [0x1234, 0x00ff]);
    }
}
