//! A synthetic observation (no rendering) for tests and benchmarks: points
//! on the faces of a 6 x 4 x 10 cm box standing at the world origin, seen
//! by cameras on an arc 0.22 m away (azimuth over 30 deg, elevation 25 to
//! 70 deg, as the observation path does), each point tracked with
//! Gaussian pixel noise while its face looks at the camera, plus the exact
//! laser outline of the box's near face at 2 cm height.

use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::klt::Track;
use super::reconstruct::{LaserReference, ReconstructInput};
use crate::math::{Intrinsics, Iso3};

/// The synthetic sequence and its truth.
#[derive(Clone, Debug)]
pub struct Sequence {
    /// Camera intrinsics (640 x 480, 60 deg horizontal field of view).
    pub intrinsics: Intrinsics,
    /// True camera poses, world frame.
    pub world_from_cam: Vec<Iso3>,
    /// The tracks.
    pub tracks: Vec<Track>,
    /// True points, world frame (m), indexed as the generator drew them.
    pub points: Vec<Vector3<f64>>,
    /// The laser's outline of the box.
    pub laser: LaserReference,
}

impl Sequence {
    /// The reconstruction's input (first camera pose taken as known, as the
    /// robot's FK gives it; no FK poses for the other frames, so the scale
    /// comes from the laser outline).
    pub fn input(&self) -> ReconstructInput<'_> {
        ReconstructInput {
            intrinsics: self.intrinsics,
            frames: self.world_from_cam.len(),
            tracks: &self.tracks,
            world_from_first_cam: self.world_from_cam[0],
            laser: Some(self.laser.clone()),
            own_cams: Vec::new(),
        }
    }
}

/// 134 frames, 600 surface points, `noise_px` pixel noise, seeded.
pub fn sequence(seed: u64, noise_px: f64) -> Sequence {
    let (intrinsics, world_from_cam, tracks, points) = generate(seed, noise_px);
    let laser = LaserReference {
        points_xy: (0..=40)
            .map(|i| [-0.03, -0.02 + 0.04 * i as f64 / 40.0])
            .collect(),
        scan_z: 0.02,
        centre_xy: [0.0, 0.0],
    };
    Sequence {
        intrinsics,
        world_from_cam,
        tracks,
        points,
        laser,
    }
}

/// Cameras, tracks and points (see the module docs).
#[allow(clippy::type_complexity)]
fn generate(seed: u64, noise_px: f64) -> (Intrinsics, Vec<Iso3>, Vec<Track>, Vec<Vector3<f64>>) {
    let k = Intrinsics::from_hfov(640, 480, 60f64.to_radians());
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let half = Vector3::new(0.03, 0.02, 0.05);
    let mut pts = Vec::new();
    let mut normals = Vec::new();
    for _ in 0..600 {
        let axis = rng.random_range(0..3usize);
        let sign = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
        let mut p = Vector3::new(
            rng.random_range(-half.x..half.x),
            rng.random_range(-half.y..half.y),
            rng.random_range(-half.z..half.z),
        );
        p[axis] = sign * half[axis];
        let mut nrm = Vector3::zeros();
        nrm[axis] = sign;
        pts.push(p + Vector3::new(0.0, 0.0, half.z));
        normals.push(nrm);
    }
    let nd = rand_distr::Normal::new(0.0, noise_px.max(1e-12)).unwrap();
    let frames = 134;
    let world_from_cams: Vec<Iso3> = (0..frames)
        .map(|i| {
            let u = i as f64 / (frames - 1) as f64;
            let az = std::f64::consts::PI + (-15.0 + 30.0 * u).to_radians() + 0.4;
            let el = (25.0 + 45.0 * u).to_radians();
            let eye = nalgebra::Point3::new(
                0.22 * el.cos() * az.cos(),
                0.22 * el.cos() * az.sin(),
                0.05 + 0.22 * el.sin(),
            );
            Iso3::face_towards(
                &eye,
                &nalgebra::Point3::new(0.0, 0.0, 0.05),
                &Vector3::new(0.0, 0.0, -1.0),
            )
        })
        .collect();
    let mut tracks = Vec::new();
    for (p, nrm) in pts.iter().zip(&normals) {
        let mut t = Track {
            id: tracks.len(),
            points: Vec::new(),
            alive: false,
        };
        for (f, w) in world_from_cams.iter().enumerate() {
            let c = w.inverse() * nalgebra::Point3::from(*p);
            let view = (w.translation.vector - p).normalize();
            let uv = k.project(&c).filter(|uv| k.contains(*uv));
            match uv {
                Some(uv) if view.dot(nrm) > 0.2 => {
                    if t.points
                        .last()
                        .is_some_and(|l: &(usize, [f32; 2])| l.0 + 1 != f)
                    {
                        break;
                    }
                    t.points.push((
                        f,
                        [
                            (uv[0] + rand_distr::Distribution::sample(&nd, &mut rng)) as f32,
                            (uv[1] + rand_distr::Distribution::sample(&nd, &mut rng)) as f32,
                        ],
                    ));
                }
                _ => {
                    if !t.points.is_empty() {
                        break;
                    }
                }
            }
        }
        if t.points.len() >= 2 {
            tracks.push(t);
        }
    }
    (k, world_from_cams, tracks, pts)
}
