//! Finding an object the laser missed (one lying below the scan plane: a
//! plate, a ring, a flat box) in one steep wrist-camera view of the hinted
//! spot: the support's colour is the image's dominant one, the object is
//! the largest blob of other colours whose pixels, cast onto the support
//! plane, land on the support near the hint. Inputs are the robot's own:
//! the image, the camera pose from its encoders and odometry, the map's
//! support height and footprint, the hint.

use image::RgbImage;

use crate::math::camera::Intrinsics;
use crate::math::{Iso3, Point3};

/// Image pixels per analysed pixel (each side).
const STEP: u32 = 4;
/// A pixel belongs to the support when its colour is this close to the
/// support's (sum of absolute 8-bit differences).
const SUPPORT_COLOUR_TOL: i32 = 45;
/// Fewest analysed pixels of a blob.
const MIN_BLOB_PX: usize = 12;

/// What the search saw.
#[derive(Clone, Debug, PartialEq)]
pub struct Found {
    /// The blob's centre on the support plane, world x, y (m): the median
    /// of its pixels' rays meeting the plane.
    pub centre_xy: [f64; 2],
    /// Analysed pixels (1 per `STEP` x `STEP` image pixels) in the blob.
    pub pixels: usize,
}

/// The object on the support plane `support_z` (world z, m) near `hint_xy`
/// (within `radius_m`), in `image` seen from `world_from_cam` (optical
/// frame: +z forward) through `k`. `on_support` says whether a world x, y
/// lies on the support's footprint. None when no blob stands out.
pub fn find_object(
    image: &RgbImage,
    k: &Intrinsics,
    world_from_cam: &Iso3,
    support_z: f64,
    hint_xy: [f64; 2],
    radius_m: f64,
    on_support: &dyn Fn([f64; 2]) -> bool,
) -> Option<Found> {
    let (w, h) = (
        (image.width() / STEP) as usize,
        (image.height() / STEP) as usize,
    );
    if w == 0 || h == 0 {
        return None;
    }
    let px = |x: usize, y: usize| {
        image
            .get_pixel(x as u32 * STEP + STEP / 2, y as u32 * STEP + STEP / 2)
            .0
    };
    let support = dominant_colour(w, h, &px);
    let centre = world_from_cam.translation.vector;
    // Per analysed pixel: where its ray meets the support plane, if it is
    // an object candidate (not the support's colour, on the support, near
    // the hint).
    let mut hit: Vec<Option<[f64; 2]>> = vec![None; w * h];
    for y in 0..h {
        for x in 0..w {
            let c = px(x, y);
            let d: i32 = (0..3)
                .map(|i| (c[i] as i32 - support[i] as i32).abs())
                .sum();
            if d <= SUPPORT_COLOUR_TOL {
                continue;
            }
            let uv = [
                (x as u32 * STEP + STEP / 2) as f64,
                (y as u32 * STEP + STEP / 2) as f64,
            ];
            let dir = world_from_cam.rotation * k.unproject(uv, 1.0).coords;
            if dir.z >= -1e-6 {
                continue;
            }
            let t = (support_z - centre.z) / dir.z;
            let p = Point3::from(centre + dir * t);
            let xy = [p.x, p.y];
            if (xy[0] - hint_xy[0]).hypot(xy[1] - hint_xy[1]) <= radius_m && on_support(xy) {
                hit[y * w + x] = Some(xy);
            }
        }
    }
    largest_blob(&hit, w, h)
}

/// The mean colour of the most common 4-bit-per-channel colour bin.
fn dominant_colour(w: usize, h: usize, px: &dyn Fn(usize, usize) -> [u8; 3]) -> [u8; 3] {
    let mut bins = vec![(0u32, [0u64; 3]); 4096];
    for y in 0..h {
        for x in 0..w {
            let c = px(x, y);
            let b =
                ((c[0] as usize >> 4) << 8) | ((c[1] as usize >> 4) << 4) | (c[2] as usize >> 4);
            bins[b].0 += 1;
            for (acc, v) in bins[b].1.iter_mut().zip(c) {
                *acc += v as u64;
            }
        }
    }
    let (n, sum) = bins
        .iter()
        .max_by_key(|b| b.0)
        .copied()
        .unwrap_or((1, [0; 3]));
    sum.map(|s| (s / n.max(1) as u64) as u8)
}

/// The largest 4-connected blob of hits and the median of its points.
fn largest_blob(hit: &[Option<[f64; 2]>], w: usize, h: usize) -> Option<Found> {
    let mut seen = vec![false; hit.len()];
    let mut best: Vec<[f64; 2]> = Vec::new();
    for start in 0..hit.len() {
        if seen[start] || hit[start].is_none() {
            continue;
        }
        let mut blob = Vec::new();
        let mut stack = vec![start];
        seen[start] = true;
        while let Some(i) = stack.pop() {
            blob.push(hit[i].unwrap_or_default());
            let mut visit = |j: usize| {
                if !seen[j] && hit[j].is_some() {
                    seen[j] = true;
                    stack.push(j);
                }
            };
            for j in crate::math::neighbours4(i, w, h) {
                visit(j);
            }
        }
        if blob.len() > best.len() {
            best = blob;
        }
    }
    if best.len() < MIN_BLOB_PX {
        return None;
    }
    let (mut xs, mut ys): (Vec<f64>, Vec<f64>) = best.iter().map(|p| (p[0], p[1])).unzip();
    Some(Found {
        centre_xy: [crate::math::median(&mut xs), crate::math::median(&mut ys)],
        pixels: best.len(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A straight-down camera 0.3 m above a beige support at z = 0.3, a
    /// red square 4 cm wide centred at (0.47, -0.02) on it.
    #[test]
    fn a_coloured_patch_on_a_plain_support_is_found_where_it_lies() {
        let k = Intrinsics::from_hfov(640, 480, 60f64.to_radians());
        let eye = Point3::new(0.45, 0.0, 0.6);
        let world_from_cam =
            crate::math::look_at(eye, Point3::new(0.45, 0.0, 0.3), crate::math::Vec3::x());
        let img = RgbImage::from_fn(640, 480, |x, y| {
            let dir =
                world_from_cam.rotation * k.unproject([x as f64 + 0.5, y as f64 + 0.5], 1.0).coords;
            let t = (0.3 - eye.z) / dir.z;
            let p = eye.coords + dir * t;
            if (p.x - 0.47).abs() < 0.02 && (p.y + 0.02).abs() < 0.02 {
                image::Rgb([200, 30, 30])
            } else {
                image::Rgb([210, 190, 150])
            }
        });
        let f = find_object(&img, &k, &world_from_cam, 0.3, [0.44, 0.03], 0.15, &|_| {
            true
        })
        .expect("the patch is found");
        assert!(
            (f.centre_xy[0] - 0.47).abs() < 0.004 && (f.centre_xy[1] + 0.02).abs() < 0.004,
            "{f:?}"
        );
        // Off the support's footprint, nothing counts.
        assert!(
            find_object(&img, &k, &world_from_cam, 0.3, [0.44, 0.03], 0.15, &|_| {
                false
            })
            .is_none()
        );
        // A plain support alone shows nothing.
        let plain = RgbImage::from_pixel(640, 480, image::Rgb([210, 190, 150]));
        assert!(find_object(
            &plain,
            &k,
            &world_from_cam,
            0.3,
            [0.44, 0.03],
            0.15,
            &|_| true
        )
        .is_none());
    }
}
