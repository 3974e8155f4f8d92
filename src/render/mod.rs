//! Headless rendering on wgpu 30: the wrist camera's frames and report
//! views, from the simulator's state at an instant.
//!
//! * Runs with no window or display, on a GPU or on Mesa's software
//!   drivers (Vulkan/lavapipe preferred, GL/llvmpipe fallback); see
//!   [`gpu`] for `GRASPBED_BACKEND`.
//! * Cameras use the project's one pinhole model,
//!   [`crate::math::camera::Intrinsics`]: a 3-D point projected with it lands
//!   on the pixel where the renderer draws it (tests hold this to 0.05 px),
//!   and the depth read back is the camera-frame z of the surface.
//! * Depth uses a reversed, infinite-far projection (stored value =
//!   near / z in a 32-bit float buffer), so linear depth is exact to about
//!   1e-7 relative.
//! * Colour: albedo and textures in linear light (textures are sRGB,
//!   mipmapped in linear light), Lambert + ambient, written to an sRGB
//!   target; images are 8-bit sRGB.
//! * The wrist camera's frame is its URDF link: +z along the view, +x
//!   right, +y down (the optical frame of [`crate::math::camera`]).
//!
//! Ground truth: the renderer reads body poses from the simulator (it must,
//! to draw them). What it returns for perception is a [`CameraImage`];
//! depth and the true pose are in [`FrameTruth`], for evaluation only.

pub mod frame;
pub mod geometry;
pub mod gpu;
pub mod overlay;
mod renderer;

pub use crate::math::look_at;
pub use frame::{CameraImage, FrameTruth, RenderedFrame, SensorEffects};
pub use gpu::{AdapterSummary, BackendChoice, Gpu};
pub use overlay::Overlay;
pub use renderer::{BodyPoses, Renderer, WorldAssets};

use crate::math::camera::Intrinsics;
use crate::math::{Iso3, Point3, Vec3};

/// Errors of the renderer.
#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    /// No usable adapter (the message says what to install).
    #[error("no renderer: {0}")]
    NoAdapter(String),
    /// A bad setting (environment variable, camera, size).
    #[error("render settings: {0}")]
    Config(String),
    /// A texture or mesh file could not be read.
    #[error("{path}: {reason}")]
    Asset {
        /// The file.
        path: String,
        /// Why.
        reason: String,
    },
    /// The GPU reported an error (validation, out of memory, lost device).
    #[error("GPU error: {0}")]
    Gpu(String),
}

/// A camera for one view: intrinsics, `world_from_cam` (optical frame) and
/// the near clipping distance.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ViewCamera {
    /// Pinhole intrinsics.
    pub intrinsics: Intrinsics,
    /// `world_from_cam`, optical frame (+z forward, +x right, +y down).
    pub world_from_cam: Iso3,
    /// Near clipping distance, m.
    pub near_m: f64,
}

impl ViewCamera {
    /// A camera at `eye` looking at `target`, with `up` (world) pointing up
    /// in the image as far as possible.
    pub fn look_at(
        eye: Point3,
        target: Point3,
        up: Vec3,
        intrinsics: Intrinsics,
        near_m: f64,
    ) -> Self {
        ViewCamera {
            intrinsics,
            world_from_cam: look_at(eye, target, up),
            near_m,
        }
    }

    /// `clip_from_world` (column-major 4 x 4) for wgpu: reversed, infinite
    /// far depth (ndc z = near / z_cam), x and y such that the pixel of a
    /// point is exactly `intrinsics.project` of it.
    pub fn clip_from_world(&self) -> nalgebra::Matrix4<f64> {
        let k = &self.intrinsics;
        let (w, h) = (k.width as f64, k.height as f64);
        #[rustfmt::skip]
        let clip_from_cam = nalgebra::Matrix4::new(
            2.0 * k.fx / w, 0.0, 2.0 * k.cx / w - 1.0, 0.0,
            0.0, -2.0 * k.fy / h, 1.0 - 2.0 * k.cy / h, 0.0,
            0.0, 0.0, 0.0, self.near_m,
            0.0, 0.0, 1.0, 0.0,
        );
        clip_from_cam * self.world_from_cam.inverse().to_homogeneous()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clip_matrix_agrees_with_the_camera_model() {
        let k = Intrinsics {
            fx: 401.0,
            fy: 377.0,
            cx: 170.3,
            cy: 99.1,
            width: 333,
            height: 211,
        };
        let cam = ViewCamera {
            intrinsics: k,
            world_from_cam: look_at(
                Point3::new(0.3, -0.2, 0.5),
                Point3::new(0.0, 0.05, 0.0),
                Vec3::z(),
            ),
            near_m: 0.01,
        };
        let m = cam.clip_from_world();
        for p in [
            Point3::new(0.01, 0.02, 0.03),
            Point3::new(-0.05, 0.1, -0.02),
        ] {
            let c = m * p.to_homogeneous();
            let (xn, yn, zn) = (c.x / c.w, c.y / c.w, c.z / c.w);
            let (u, v) = ((xn + 1.0) / 2.0 * 333.0, (1.0 - yn) / 2.0 * 211.0);
            let pc = cam.world_from_cam.inverse() * p;
            let uv = k.project(&pc).unwrap_or_default();
            assert!((u - uv[0]).abs() < 1e-9 && (v - uv[1]).abs() < 1e-9);
            assert!((zn - 0.01 / pc.z).abs() < 1e-12);
        }
    }

    #[test]
    fn look_at_keeps_world_up_at_the_top_of_the_image() {
        let w = look_at(Point3::new(1.0, 0.0, 1.0), Point3::origin(), Vec3::z());
        let cam_from_world = w.inverse();
        let k = Intrinsics::default();
        let above = k
            .project(&(cam_from_world * Point3::new(0.0, 0.0, 0.1)))
            .unwrap_or_default();
        let centre = k
            .project(&(cam_from_world * Point3::origin()))
            .unwrap_or_default();
        assert!((centre[0] - 320.0).abs() < 1e-6 && (centre[1] - 240.0).abs() < 1e-6);
        assert!(above[1] < centre[1], "world up is image up");
    }
}
