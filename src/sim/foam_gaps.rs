//! The foam cells' gaps to a convex-polyhedral object, found by
//! projecting its faces onto the pad instead of casting one ray per cell.
//!
//! Every cell's ray runs along the same direction (the pad's normal), so
//! the gaps are the object's height field over the pad: each face of a
//! convex part that the pad's footprint overlaps is rasterised into the
//! cells whose centres it covers. Written here rather than using parry's
//! `cast_ray` per cell for two measured reasons (parry 0.31):
//!
//! - on a 30 mm ball's 24 x 24 hull, parry's ray casts read up to 5.6 mm
//!   farther than the ball (whose facets lie within 0.26 mm of it); these
//!   projections read within 0.27 mm (`tests` below). Its GJK ray cast
//!   (`minkowski_ray_cast`) has known time-of-impact errors
//!   (dimforge/parry#429);
//! - its GJK ray casts took about 39 % of the time of two direct bottle
//!   trials and one cup trial (perf), 280 rays a step.
//!
//! The result is that of a solid ray cast (a ray that starts inside the
//! part reads 0 from its origin). Shapes that are not convex polyhedra,
//! cuboids or compounds of them keep parry's ray casts (exact on its
//! primitives).
//!
//! Frames: the part's vertices in its collider's frame; the face frame of
//! [`crate::sim::pad::PadFace::pad_from_face`] (x width, y the normal
//! towards the object, z length). Metres.

use rapier3d::prelude::*;

use crate::math::{from_rapier, Iso3, Point3};

/// One convex part: its pose in the collider, vertices and triangles.
#[derive(Clone, Debug)]
struct Part {
    collider_from_part: Iso3,
    verts: Vec<Point3>,
    tris: Vec<[u32; 3]>,
}

/// A part's nearest gap over a face's cells, m, and that cell's index;
/// None where no cell meets the part.
pub type PartNearest = Option<(f64, usize)>;

/// An object's collision shape as triangulated convex parts.
#[derive(Clone, Debug)]
pub struct HeightFieldTarget {
    parts: Vec<Part>,
}

impl HeightFieldTarget {
    /// The parts of `shape`, or None when it is not made of convex
    /// polyhedra and cuboids.
    pub fn new(shape: &SharedShape) -> Option<Self> {
        let one = |pose: Iso3, s: &SharedShape| -> Option<Part> {
            let (v, t) = if let Some(c) = s.as_convex_polyhedron() {
                c.to_trimesh()
            } else if let Some(c) = s.as_cuboid() {
                c.to_trimesh()
            } else {
                return None;
            };
            Some(Part {
                collider_from_part: pose,
                verts: v
                    .iter()
                    .map(|p| Point3::new(p.x as f64, p.y as f64, p.z as f64))
                    .collect(),
                tris: t,
            })
        };
        let parts = match shape.as_compound() {
            Some(c) => c
                .shapes()
                .iter()
                .map(|(pose, s)| one(from_rapier(pose), s))
                .collect::<Option<Vec<_>>>()?,
            None => vec![one(Iso3::identity(), shape)?],
        };
        Some(HeightFieldTarget { parts })
    }

    /// Each cell's gap along the face's normal from the uncompressed face,
    /// m, as [`crate::sim::pad::PadFoamContacts`] measures it with rays
    /// from `depth_m` behind the face reaching `reach_m` in front: None
    /// where the object is not within that span, `-depth_m` where the ray
    /// starts inside it. `face_from_collider` places the object;
    /// `centres` are the cells' (x, z) in the face's plane.
    pub fn gaps(
        &self,
        face_from_collider: &Iso3,
        centres: &[[f64; 2]],
        depth_m: f64,
        reach_m: f64,
    ) -> Vec<Option<f64>> {
        self.gaps_by_part(face_from_collider, centres, depth_m, reach_m)
            .0
    }

    /// [`Self::gaps`], and for each part (the compound's order; one for a
    /// single shape) its nearest gap over the cells (m) and that cell's
    /// index, or None where no cell meets the part.
    pub fn gaps_by_part(
        &self,
        face_from_collider: &Iso3,
        centres: &[[f64; 2]],
        depth_m: f64,
        reach_m: f64,
    ) -> (Vec<Option<f64>>, Vec<PartNearest>) {
        let mut best: Vec<Option<f64>> = vec![None; centres.len()];
        let mut part_nearest: Vec<PartNearest> = vec![None; self.parts.len()];
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for c in centres {
            for a in 0..2 {
                lo[a] = lo[a].min(c[a]);
                hi[a] = hi[a].max(c[a]);
            }
        }
        let mut entry = vec![f64::INFINITY; centres.len()];
        let mut exit = vec![f64::NEG_INFINITY; centres.len()];
        for (pi, part) in self.parts.iter().enumerate() {
            let face_from_part = face_from_collider * part.collider_from_part;
            let v: Vec<Point3> = part.verts.iter().map(|p| face_from_part * p).collect();
            entry.fill(f64::INFINITY);
            exit.fill(f64::NEG_INFINITY);
            for t in &part.tris {
                let [a, b, c] = t.map(|i| v[i as usize]);
                let (bx0, bx1) = (a.x.min(b.x).min(c.x), a.x.max(b.x).max(c.x));
                let (bz0, bz1) = (a.z.min(b.z).min(c.z), a.z.max(b.z).max(c.z));
                if bx1 < lo[0] || bx0 > hi[0] || bz1 < lo[1] || bz0 > hi[1] {
                    continue;
                }
                // The triangle's projection onto the face plane (x, z).
                let det = (b.x - a.x) * (c.z - a.z) - (c.x - a.x) * (b.z - a.z);
                if det.abs() < 1e-14 {
                    continue;
                }
                for (k, p) in centres.iter().enumerate() {
                    if p[0] < bx0 || p[0] > bx1 || p[1] < bz0 || p[1] > bz1 {
                        continue;
                    }
                    let u = ((p[0] - a.x) * (c.z - a.z) - (c.x - a.x) * (p[1] - a.z)) / det;
                    let w = ((b.x - a.x) * (p[1] - a.z) - (p[0] - a.x) * (b.z - a.z)) / det;
                    const EPS: f64 = -1e-12;
                    if u < EPS || w < EPS || u + w > 1.0 - EPS {
                        continue;
                    }
                    let y = a.y + u * (b.y - a.y) + w * (c.y - a.y);
                    entry[k] = entry[k].min(y);
                    exit[k] = exit[k].max(y);
                }
            }
            for k in 0..centres.len() {
                // A line through a convex part enters at its lowest
                // crossing and leaves at its highest.
                let (e, x) = (entry[k], exit[k]);
                if !(e.is_finite() && x >= -depth_m && e <= reach_m) {
                    continue;
                }
                let g = e.max(-depth_m);
                best[k] = Some(best[k].map_or(g, |b: f64| b.min(g)));
                if part_nearest[pi].is_none_or(|(n, _)| g < n) {
                    part_nearest[pi] = Some((g, k));
                }
            }
        }
        (best, part_nearest)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Gaps by parry's solid ray casts, as the pad measured them before.
    fn ray_gaps(
        shape: &SharedShape,
        world_from_face: &Iso3,
        centres: &[[f64; 2]],
        depth_m: f64,
        reach_m: f64,
    ) -> Vec<Option<f64>> {
        let n = world_from_face.rotation * crate::math::Vec3::y();
        let dir = Vector::new(n.x as f32, n.y as f32, n.z as f32);
        centres
            .iter()
            .map(|c| {
                let o = world_from_face * Point3::new(c[0], -depth_m, c[1]);
                let ray = Ray::new(Vector::new(o.x as f32, o.y as f32, o.z as f32), dir);
                shape
                    .cast_ray(&Pose::IDENTITY, &ray, (depth_m + reach_m) as f32, true)
                    .map(|t| t as f64 - depth_m)
            })
            .collect()
    }

    #[test]
    fn projected_faces_give_the_gaps_of_exact_ray_casts() {
        // A ball's hull against the ball itself (its facets lie within
        // 0.26 mm of the sphere), and two boxes against parry's exact
        // cuboid ray casts.
        let ball = SharedShape::ball(0.03);
        let (bv, _) = ball.as_ball().unwrap().to_trimesh(24, 24);
        let hull = SharedShape::convex_hull(&bv).unwrap();
        let part = |x: f32, y: f32, h: [f32; 3]| {
            (
                Pose::from_translation(Vector::new(x, y, 0.0)),
                SharedShape::cuboid(h[0], h[1], h[2]),
            )
        };
        let parts = vec![
            part(-0.01, 0.0, [0.01, 0.02, 0.015]),
            part(0.012, 0.004, [0.012, 0.02, 0.02]),
        ];
        let boxes = SharedShape::compound(parts.clone());
        let centres: Vec<[f64; 2]> = (0..10)
            .flat_map(|i| {
                (0..14).map(move |j| [-0.0117 + 0.0026 * i as f64, -0.0167 + 0.0026 * j as f64])
            })
            .collect();
        let mut compared = 0;
        for (name, shape, tol) in [("hull", &hull, 3e-4), ("boxes", &boxes, 2e-6)] {
            let target = HeightFieldTarget::new(shape).unwrap();
            for (k, y) in [0.028, 0.031, 0.02, 0.036].iter().enumerate() {
                // The face below the object, tilted a little, at y from
                // the object's centre.
                let world_from_face = Iso3::new(
                    crate::math::Vec3::new(0.003 * k as f64, -y, 0.002),
                    crate::math::Vec3::new(0.1 * k as f64, 0.05, -0.08 * k as f64),
                );
                let want: Vec<Option<f64>> = if name == "hull" {
                    ray_gaps(&ball, &world_from_face, &centres, 0.004, 0.005)
                } else {
                    // The nearer of the two boxes' own casts.
                    let per: Vec<Vec<Option<f64>>> = parts
                        .iter()
                        .map(|(pose, s)| {
                            let f = crate::math::from_rapier(pose).inverse() * world_from_face;
                            ray_gaps(s, &f, &centres, 0.004, 0.005)
                        })
                        .collect();
                    (0..centres.len())
                        .map(|c| per.iter().filter_map(|g| g[c]).reduce(f64::min))
                        .collect()
                };
                let got = target.gaps(&world_from_face.inverse(), &centres, 0.004, 0.005);
                if name == "boxes" {
                    // Each part's nearest gap is the nearest of its own
                    // cast, at a cell where its cast reads that gap.
                    let (_, nearest) =
                        target.gaps_by_part(&world_from_face.inverse(), &centres, 0.004, 0.005);
                    assert_eq!(nearest.len(), 2);
                    for ((pose, part), n) in parts.iter().zip(&nearest) {
                        let f = crate::math::from_rapier(pose).inverse() * world_from_face;
                        let own = ray_gaps(part, &f, &centres, 0.004, 0.005);
                        let want = own.iter().flatten().copied().reduce(f64::min);
                        match (want, n) {
                            (Some(w), Some((g, cell))) => {
                                assert!((w - g).abs() < tol, "{k}: {w} vs {g}");
                                let at = own[*cell].unwrap_or(f64::NAN);
                                assert!((at - g).abs() < tol, "{k}: cell {cell} reads {at}");
                            }
                            (None, None) => {}
                            _ => panic!("{k}: {want:?} vs {n:?}"),
                        }
                    }
                }
                for (c, (w, g)) in want.iter().zip(&got).enumerate() {
                    match (w, g) {
                        (Some(w), Some(g)) => {
                            assert!((w - g).abs() < tol, "{name} {k} cell {c}: {w} vs {g}");
                            compared += 1;
                        }
                        (None, None) => {}
                        // The hull lies inside the ball: at the reach's
                        // end one may just miss what the other hits.
                        (Some(w), None) | (None, Some(w)) if name == "hull" && *w > 0.0047 => {}
                        _ => panic!("{name} {k} cell {c}: {w:?} vs {g:?}"),
                    }
                }
            }
        }
        // The poses put the object in front of, across and into the foam.
        assert!(compared > 200, "{compared}");
    }
}
