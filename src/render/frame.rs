//! Rendered frames: what the camera sees (for perception) and what the
//! renderer knows (for evaluation only), kept in separate types so that
//! perception code can take the one without the other.

use std::path::Path;

use image::{ImageBuffer, Luma, RgbImage};
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};

use crate::math::Iso3;
pub use crate::robot::interface::{to_gray, CameraImage};

/// What only the renderer knows about a frame. Evaluation and reports
/// only: never an input to perception or planning.
#[derive(Clone, Debug)]
pub struct FrameTruth {
    /// Linear depth per pixel (camera-frame z, metres), row-major;
    /// `f32::INFINITY` where nothing was drawn.
    pub depth_m: Vec<f32>,
    /// True `world_from_cam` (optical frame: +z forward, +x right, +y down).
    pub world_from_cam: Iso3,
}

impl FrameTruth {
    /// Depth at integer pixel (x, y), metres.
    pub fn depth_at(&self, width: u32, x: u32, y: u32) -> f32 {
        self.depth_m[(y * width + x) as usize]
    }

    /// Writes depth as a 16-bit PNG in millimetres (0 = nothing drawn;
    /// values above 65.535 m saturate).
    pub fn write_depth_png(&self, width: u32, height: u32, path: &Path) -> image::ImageResult<()> {
        let img: ImageBuffer<Luma<u16>, Vec<u16>> = ImageBuffer::from_fn(width, height, |x, y| {
            let d = self.depth_at(width, x, y);
            Luma([if d.is_finite() {
                (d * 1000.0).round().clamp(0.0, 65535.0) as u16
            } else {
                0
            }])
        });
        img.save(path)
    }
}

/// One rendered frame: the camera image plus the evaluation-only truth.
#[derive(Clone, Debug)]
pub struct RenderedFrame {
    /// The camera's output.
    pub image: CameraImage,
    /// Depth and pose, evaluation only.
    pub truth: FrameTruth,
}

/// Seeded sensor effects applied after rendering. Off by default.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SensorEffects {
    /// Gaussian noise per channel, 8-bit levels (1 sigma). 0 = off.
    pub noise_std: f64,
    /// Exposure gain on linear radiance. 1 = off.
    pub exposure_gain: f64,
    /// Seed of the noise; combined with the frame index.
    pub seed: u64,
}

impl Default for SensorEffects {
    fn default() -> Self {
        Self {
            noise_std: 0.0,
            exposure_gain: 1.0,
            seed: 0,
        }
    }
}

impl SensorEffects {
    /// True when the effects change nothing.
    pub fn is_off(&self) -> bool {
        self.noise_std == 0.0 && self.exposure_gain == 1.0
    }

    /// Applies gain (in linear light) then noise (in 8-bit levels) to an
    /// sRGB image. The noise of frame `index` is the same for the same seed.
    pub fn apply(&self, rgb: &mut RgbImage, index: u64) {
        if self.is_off() {
            return;
        }
        if self.exposure_gain != 1.0 {
            let lut: Vec<u8> = (0..=255u8)
                .map(|v| linear_to_srgb8(srgb8_to_linear(v) * self.exposure_gain as f32))
                .collect();
            for p in rgb.pixels_mut() {
                for c in p.0.iter_mut() {
                    *c = lut[*c as usize];
                }
            }
        }
        if self.noise_std > 0.0 {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(
                self.seed ^ index.wrapping_mul(0x9E37_79B9_7F4A_7C15),
            );
            let normal = Normal::new(0.0, self.noise_std).unwrap_or_else(|_| {
                Normal::new(0.0, 0.0).unwrap_or_else(|_| unreachable!("zero sigma is valid"))
            });
            for p in rgb.pixels_mut() {
                for c in p.0.iter_mut() {
                    let v = *c as f64 + normal.sample(&mut rng);
                    *c = v.round().clamp(0.0, 255.0) as u8;
                }
            }
        }
    }
}

/// sRGB 8-bit value to linear light in 0..1.
pub fn srgb8_to_linear(v: u8) -> f32 {
    let c = v as f32 / 255.0;
    if c <= 0.04045 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }
}

/// Linear light (clamped to 0..1) to an sRGB 8-bit value.
pub fn linear_to_srgb8(l: f32) -> u8 {
    let l = l.clamp(0.0, 1.0);
    let c = if l <= 0.003_130_8 {
        l * 12.92
    } else {
        1.055 * l.powf(1.0 / 2.4) - 0.055
    };
    (c * 255.0).round().clamp(0.0, 255.0) as u8
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn srgb_round_trips_every_level() {
        for v in 0..=255u8 {
            assert_eq!(linear_to_srgb8(srgb8_to_linear(v)), v);
        }
    }

    #[test]
    fn noise_is_seeded_and_gain_brightens() {
        let img = RgbImage::from_pixel(16, 16, image::Rgb([100, 120, 140]));
        let fx = SensorEffects {
            noise_std: 3.0,
            exposure_gain: 1.0,
            seed: 7,
        };
        let (mut a, mut b, mut c) = (img.clone(), img.clone(), img.clone());
        fx.apply(&mut a, 0);
        fx.apply(&mut b, 0);
        fx.apply(&mut c, 1);
        assert_eq!(a, b);
        assert_ne!(a, c);
        let mean_abs: f64 = a
            .pixels()
            .zip(img.pixels())
            .flat_map(|(p, q)| (0..3).map(move |k| (p.0[k] as f64 - q.0[k] as f64).abs()))
            .sum::<f64>()
            / (16.0 * 16.0 * 3.0);
        // E|N(0, 3)| = 3 sqrt(2/pi) = 2.39.
        assert!((mean_abs - 2.39).abs() < 0.4, "mean |noise| {mean_abs}");
        let mut d = img.clone();
        SensorEffects {
            noise_std: 0.0,
            exposure_gain: 2.0,
            seed: 0,
        }
        .apply(&mut d, 0);
        let p = d.get_pixel(0, 0).0;
        assert!(p[0] > 100 && p[0] == linear_to_srgb8(srgb8_to_linear(100) * 2.0));
    }
}
