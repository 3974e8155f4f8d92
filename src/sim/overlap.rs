//! How deep two sets of convex shapes overlap, measured without the
//! contact solver: the judge's "hand inside the object" depth.
//!
//! Each convex part is kept as its face planes and as points on its
//! surface. The overlap depth of two parts is the deepest such point of
//! either inside the other, a point's depth inside a convex part being its
//! distance to the nearest face plane. Written here rather than taken from
//! parry's contact query or rapier's contact manifolds because those were
//! measured to be wrong for this use (oracle trials, rapier 0.36 / parry
//! 0.31):
//!
//! - manifold points the solver did not use read 10-15 mm deep for one
//!   step (a manifold with no solver contacts on a decomposition's part);
//! - parry's contact query of a pad against a 30-part decomposition read
//!   17.9 mm while every manifold of the pair was apart;
//! - solver contacts on a decomposition's parts read 17.7 mm for four
//!   steps while the object sat still in the closing jaws.
//!
//! Plane tests have no iteration to fail.
//!
//! Frames: each part in its collider's frame; [`overlap_depth`] takes
//! both colliders' `world_from_collider`. Metres.

use rapier3d::prelude::*;

use crate::math::{Iso3, Point3, Vec3};

/// Spacing of the sample points along each face's edges, m; inside the
/// faces they are twice as far apart. A flat face pressed on a curved body
/// reads its depth low by the sag between samples, on a 20 mm radius at
/// most 0.1 mm.
pub const SAMPLE_SPACING_M: f64 = 0.002;

/// One convex part of a collider, in the collider's frame.
#[derive(Clone, Debug)]
pub struct ConvexPart {
    /// Outward face normals and offsets: a point p is inside iff
    /// n . p <= d for every (n, d).
    planes: Vec<(Vec3, f64)>,
    /// Points on the surface (vertices, and a grid on each triangle).
    samples: Vec<Point3>,
    /// Bounding box, min and max corners.
    bounds: (Point3, Point3),
}

impl ConvexPart {
    /// The part bounded by the convex triangle mesh `verts`, `tris`, its
    /// faces sampled every `spacing_m` (None: vertices only).
    fn from_trimesh(verts: &[Point3], tris: &[[u32; 3]], spacing_m: Option<f64>) -> Option<Self> {
        let centre = verts.iter().map(|p| p.coords).sum::<Vec3>() / verts.len().max(1) as f64;
        let mut planes = Vec::with_capacity(tris.len());
        let mut samples: Vec<Point3> = verts.to_vec();
        for t in tris {
            let [a, b, c] = t.map(|i| verts[i as usize]);
            let n = (b - a).cross(&(c - a));
            let area2 = n.norm();
            if area2 < 1e-14 {
                continue;
            }
            let mut n = n / area2;
            // Winding is not trusted: the normal points away from the centre.
            if n.dot(&(a.coords - centre)) < 0.0 {
                n = -n;
            }
            // Coplanar triangles (a fan on a flat face) give one plane.
            let d = n.dot(&a.coords);
            if !planes
                .iter()
                .any(|(m, e): &(Vec3, f64)| m.dot(&n) > 1.0 - 1e-9 && (e - d).abs() < 1e-7)
            {
                planes.push((n, d));
            }
            let Some(spacing_m) = spacing_m else {
                continue;
            };
            // The edges every `spacing_m`, the inside on a grid twice as
            // coarse: a corner or an edge of the other shape in the face
            // is among its vertices, or crosses the grid.
            for (p, q) in [(a, b), (b, c), (c, a)] {
                let k = ((q - p).norm() / spacing_m).ceil().max(1.0) as usize;
                samples.extend((1..k).map(|i| p + (q - p) * (i as f64 / k as f64)));
            }
            let longest = (b - a).norm().max((c - b).norm()).max((a - c).norm());
            let k = (longest / (2.0 * spacing_m)).ceil().max(1.0) as usize;
            for i in 1..k {
                for j in 1..(k - i) {
                    let (u, v) = (i as f64 / k as f64, j as f64 / k as f64);
                    samples.push(a + (b - a) * u + (c - a) * v);
                }
            }
        }
        if planes.len() < 4 {
            // Not a solid (a flat or degenerate part).
            return None;
        }
        let mut lo = verts[0];
        let mut hi = verts[0];
        for p in verts {
            lo = lo.inf(p);
            hi = hi.sup(p);
        }
        Some(ConvexPart {
            planes,
            samples,
            bounds: (lo, hi),
        })
    }

    /// Depth of `p` (this part's frame) inside the part, m; 0 outside.
    fn depth(&self, p: &Point3) -> f64 {
        let (lo, hi) = &self.bounds;
        if (0..3).any(|a| p[a] < lo[a] || p[a] > hi[a]) {
            return 0.0;
        }
        let mut depth = f64::INFINITY;
        for (n, d) in &self.planes {
            let h = d - n.dot(&p.coords);
            if h <= 0.0 {
                return 0.0;
            }
            depth = depth.min(h);
        }
        depth
    }
}

/// The convex parts of a collider shape, each in the collider's frame
/// (a compound's parts at their poses), their faces sampled every
/// `spacing_m` (None: their vertices only). Shapes other than convex
/// polyhedra, cuboids, balls and compounds of them give no parts.
///
/// The hand's few large faces are sampled, the objects' many small ones
/// are not: an object's corner poking into a hand face is one of its
/// vertices, and a hand edge or corner inside an object is among the
/// hand's samples. Sampling the objects' faces too made 76 oracle trials
/// take 59 s against 34 s (a smooth body's hull has about a thousand
/// faces).
pub fn convex_parts(shape: &SharedShape, spacing_m: Option<f64>) -> Vec<ConvexPart> {
    let mut out = Vec::new();
    let mut push = |pose: Iso3, s: &SharedShape| {
        let (v, t) = if let Some(c) = s.as_convex_polyhedron() {
            c.to_trimesh()
        } else if let Some(c) = s.as_cuboid() {
            c.to_trimesh()
        } else if let Some(b) = s.as_ball() {
            b.to_trimesh(10, 10)
        } else {
            return;
        };
        let v: Vec<Point3> = v
            .iter()
            .map(|p| pose * Point3::new(p.x as f64, p.y as f64, p.z as f64))
            .collect();
        if let Some(p) = ConvexPart::from_trimesh(&v, &t, spacing_m) {
            out.push(p);
        }
    };
    match shape.as_compound() {
        Some(c) => {
            for (pose, s) in c.shapes() {
                push(crate::math::from_rapier(pose), s);
            }
        }
        None => push(Iso3::identity(), shape),
    }
    out
}

/// A box of half extents `half` (m) placed by `frame_from_box`, its faces
/// sampled every `spacing_m`.
pub fn box_part(frame_from_box: &Iso3, half: Vec3, spacing_m: f64) -> Option<ConvexPart> {
    let (v, t) = Cuboid::new(Vector::new(half.x as f32, half.y as f32, half.z as f32)).to_trimesh();
    let v: Vec<Point3> = v
        .iter()
        .map(|p| frame_from_box * Point3::new(p.x as f64, p.y as f64, p.z as f64))
        .collect();
    ConvexPart::from_trimesh(&v, &t, Some(spacing_m))
}

/// The deepest point of either set of parts inside the other, m (>= 0):
/// `a` placed by `world_from_a`, `b` by `world_from_b`.
pub fn overlap_depth(
    world_from_a: &Iso3,
    a: &[ConvexPart],
    world_from_b: &Iso3,
    b: &[ConvexPart],
) -> f64 {
    let b_from_a = world_from_b.inverse() * world_from_a;
    let a_from_b = b_from_a.inverse();
    deepest_inside(&b_from_a, a, b).max(deepest_inside(&a_from_b, b, a))
}

/// The deepest of `src`'s samples inside any of `dst`'s parts, m (>= 0);
/// `dst_from_src` maps `src`'s frame to `dst`'s. Only the samples inside
/// a `dst` part's bounding box (taken into `src`'s frame) are moved and
/// tested.
fn deepest_inside(dst_from_src: &Iso3, src: &[ConvexPart], dst: &[ConvexPart]) -> f64 {
    let src_from_dst = dst_from_src.inverse();
    let boxes: Vec<(Point3, Point3)> = dst
        .iter()
        .map(|d| {
            let (lo, hi) = d.bounds;
            let mut blo = Point3::new(f64::INFINITY, f64::INFINITY, f64::INFINITY);
            let mut bhi = -blo;
            for k in 0..8 {
                let c = Point3::new(
                    if k & 1 == 0 { lo.x } else { hi.x },
                    if k & 2 == 0 { lo.y } else { hi.y },
                    if k & 4 == 0 { lo.z } else { hi.z },
                );
                let q = src_from_dst * c;
                blo = blo.inf(&q);
                bhi = bhi.sup(&q);
            }
            (blo, bhi)
        })
        .collect();
    let inside =
        |p: &Point3, (lo, hi): &(Point3, Point3)| (0..3).all(|a| p[a] >= lo[a] && p[a] <= hi[a]);
    let mut deepest = 0.0f64;
    let mut near: Vec<usize> = Vec::with_capacity(dst.len());
    for s in src {
        // Only the dst parts whose boxes meet this part's.
        near.clear();
        near.extend(
            boxes
                .iter()
                .enumerate()
                .filter(|(_, b)| (0..3).all(|a| s.bounds.0[a] <= b.1[a] && s.bounds.1[a] >= b.0[a]))
                .map(|(k, _)| k),
        );
        if near.is_empty() {
            continue;
        }
        for p in &s.samples {
            for &k in &near {
                if inside(p, &boxes[k]) {
                    deepest = deepest.max(dst[k].depth(&(dst_from_src * p)));
                }
            }
        }
    }
    deepest
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cube(half: f32) -> Vec<ConvexPart> {
        convex_parts(
            &SharedShape::cuboid(half, half, half),
            Some(SAMPLE_SPACING_M),
        )
    }

    #[test]
    fn overlapping_cubes_read_their_overlap_and_apart_ones_none() {
        let a = cube(0.01);
        let b = cube(0.02);
        let at = |x: f64| Iso3::translation(x, 0.0, 0.0);
        // Faces 3 mm into each other: a's face at x = 0.027 - 0.01.
        let d = overlap_depth(&at(0.027), &a, &at(0.0), &b);
        assert!((d - 0.003).abs() < 1e-6, "{d}");
        assert_eq!(overlap_depth(&at(0.031), &a, &at(0.0), &b), 0.0);
        // A corner of a rotated cube poking 2 mm into a face.
        let r = Iso3::new(
            Vec3::new(0.02 + 0.01 * 3f64.sqrt() - 0.002, 0.0, 0.0),
            Vec3::new(0.0, 0.0, 0.0),
        ) * nalgebra::UnitQuaternion::rotation_between(
            &Vec3::new(-1.0, -1.0, -1.0).normalize(),
            &Vec3::new(-1.0, 0.0, 0.0),
        )
        .map(|q| Iso3::from_parts(nalgebra::Translation3::identity(), q))
        .unwrap_or_else(Iso3::identity);
        let d = overlap_depth(&r, &a, &at(0.0), &b);
        assert!((d - 0.002).abs() < 1e-5, "{d}");
    }

    #[test]
    fn a_compound_reads_the_part_that_holds_the_point() {
        let parts = vec![
            (
                Pose::from_translation(Vector::new(-0.01, 0.0, 0.0)),
                SharedShape::cuboid(0.01, 0.01, 0.01),
            ),
            (
                Pose::from_translation(Vector::new(0.01, 0.0, 0.0)),
                SharedShape::cuboid(0.01, 0.01, 0.01),
            ),
        ];
        let c = convex_parts(&SharedShape::compound(parts), None);
        assert_eq!(c.len(), 2);
        let small = cube(0.002);
        // A 4 mm cube centred 5 mm inside the top face of the right part.
        let d = overlap_depth(
            &Iso3::translation(0.01, 0.0, 0.005),
            &small,
            &Iso3::identity(),
            &c,
        );
        assert!((d - 0.007).abs() < 1e-6, "{d}");
    }
}
