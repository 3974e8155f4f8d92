//! The one pinhole camera model of the project, shared by the renderer and
//! perception.
//!
//! # Convention
//!
//! * Camera (optical) frame: +z is the viewing direction, +x points right in
//!   the image, +y points down. `cam_from_world` maps world points into it.
//! * Pixel coordinates (u, v): u grows to the right, v grows downwards, in
//!   pixels. The **centre** of the top-left pixel is (0.5, 0.5); the image
//!   spans [0, width] x [0, height]. A principal point in the middle of the
//!   image is therefore (width / 2, height / 2).
//! * Projection of a camera-frame point (x, y, z), z > 0:
//!   u = fx * x / z + cx, v = fy * y / z + cy. No lens distortion.
//! * Depth is the camera-frame z (not the ray length), metres.

use crate::math::{Point3, Vec3};

/// Why intrinsics are unusable.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct InvalidIntrinsics(pub String);

/// Pinhole intrinsics: focal lengths and principal point in pixels, image size.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Intrinsics {
    /// Focal length along u, pixels.
    pub fx: f64,
    /// Focal length along v, pixels.
    pub fy: f64,
    /// Principal point u, pixels (pixel-centre convention above).
    pub cx: f64,
    /// Principal point v, pixels.
    pub cy: f64,
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
}

impl Default for Intrinsics {
    /// 640 x 480 with a 60 degree horizontal field of view, like a small
    /// wrist camera; square pixels, centred principal point.
    fn default() -> Self {
        Self::from_hfov(640, 480, 60f64.to_radians())
    }
}

impl Intrinsics {
    /// Square-pixel intrinsics from an image size and a horizontal field of
    /// view in radians, principal point at the image centre.
    pub fn from_hfov(width: u32, height: u32, hfov_rad: f64) -> Self {
        let f = width as f64 / 2.0 / (hfov_rad / 2.0).tan();
        Self {
            fx: f,
            fy: f,
            cx: width as f64 / 2.0,
            cy: height as f64 / 2.0,
            width,
            height,
        }
    }

    /// Projects a camera-frame point to pixel coordinates; None behind the camera.
    pub fn project(&self, p: &Point3) -> Option<[f64; 2]> {
        (p.z > 1e-9).then(|| [self.fx * p.x / p.z + self.cx, self.fy * p.y / p.z + self.cy])
    }

    /// True if pixel coordinates fall inside the image.
    pub fn contains(&self, uv: [f64; 2]) -> bool {
        uv[0] >= 0.0 && uv[1] >= 0.0 && uv[0] < self.width as f64 && uv[1] < self.height as f64
    }

    /// The camera-frame point at pixel (u, v) with depth `z` (camera-frame z), metres.
    pub fn unproject(&self, uv: [f64; 2], z: f64) -> Point3 {
        Point3::new(
            (uv[0] - self.cx) / self.fx * z,
            (uv[1] - self.cy) / self.fy * z,
            z,
        )
    }

    /// Unit viewing ray through pixel (u, v), camera frame.
    pub fn ray(&self, uv: [f64; 2]) -> Vec3 {
        self.unproject(uv, 1.0).coords.normalize()
    }

    /// Horizontal field of view, radians.
    pub fn hfov(&self) -> f64 {
        2.0 * (self.width as f64 / 2.0 / self.fx).atan()
    }

    /// The 3 x 3 calibration matrix K.
    pub fn k(&self) -> nalgebra::Matrix3<f64> {
        nalgebra::Matrix3::new(self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0)
    }

    /// Checks the values: positive finite focal lengths, a principal point
    /// inside the image, a non-empty image. Returns the reason if not.
    pub fn validate(&self) -> Result<(), InvalidIntrinsics> {
        let finite = [self.fx, self.fy, self.cx, self.cy]
            .iter()
            .all(|v| v.is_finite());
        if !finite || self.fx <= 0.0 || self.fy <= 0.0 {
            return Err(InvalidIntrinsics(format!(
                "focal lengths must be positive and finite, got fx {} fy {}",
                self.fx, self.fy
            )));
        }
        if self.width == 0 || self.height == 0 {
            return Err(InvalidIntrinsics(format!(
                "image size {}x{} is empty",
                self.width, self.height
            )));
        }
        if !self.contains([self.cx, self.cy]) {
            return Err(InvalidIntrinsics(format!(
                "principal point ({}, {}) lies outside the {}x{} image",
                self.cx, self.cy, self.width, self.height
            )));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_is_a_640x480_wrist_camera() {
        let k = Intrinsics::default();
        assert_eq!((k.width, k.height), (640, 480));
        assert!((k.hfov().to_degrees() - 60.0).abs() < 1e-9);
        assert!(k.validate().is_ok());
    }

    #[test]
    fn optical_axis_hits_the_principal_point_and_axes_point_right_and_down() {
        let k = Intrinsics::default();
        let c = k.project(&Point3::new(0.0, 0.0, 0.5)).unwrap();
        assert_eq!(c, [320.0, 240.0]);
        let right = k.project(&Point3::new(0.1, 0.0, 1.0)).unwrap();
        let down = k.project(&Point3::new(0.0, 0.1, 1.0)).unwrap();
        assert!(right[0] > 320.0 && down[1] > 240.0);
        assert!(k.project(&Point3::new(0.0, 0.0, -1.0)).is_none());
    }

    #[test]
    fn project_unproject_round_trip() {
        let k = Intrinsics {
            fx: 500.0,
            fy: 480.0,
            cx: 331.5,
            cy: 200.25,
            width: 663,
            height: 421,
        };
        for p in [Point3::new(0.1, -0.05, 0.4), Point3::new(-0.2, 0.1, 1.3)] {
            let uv = k.project(&p).unwrap();
            let q = k.unproject(uv, p.z);
            assert!((q - p).norm() < 1e-12);
            assert!((k.ray(uv) - p.coords.normalize()).norm() < 1e-12);
        }
    }

    #[test]
    fn bad_intrinsics_are_rejected() {
        let k = Intrinsics {
            fx: -1.0,
            ..Default::default()
        };
        assert!(k.validate().unwrap_err().0.contains("focal"));
        let k = Intrinsics {
            cx: 900.0,
            ..Default::default()
        };
        assert!(k.validate().unwrap_err().0.contains("outside"));
    }
}
