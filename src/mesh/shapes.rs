//! Procedural closed triangle meshes with texture coordinates: boxes,
//! surfaces of revolution (lathe), tubes along an arc. Used to build the
//! object catalogue. Units: metres; every mesh is closed with outward
//! (counter-clockwise) triangles so its signed volume is positive.

use crate::math::Point3;
use crate::mesh::TriMesh;

/// An axis-aligned box centred at the origin with full extents `size`
/// (metres). UVs: the six faces tile a 3 x 2 atlas.
pub fn box_mesh(size: [f64; 3]) -> TriMesh {
    let h = [size[0] / 2.0, size[1] / 2.0, size[2] / 2.0];
    // (normal axis, sign): each face's corners are listed counter-clockwise from outside.
    let faces: [([f64; 3], [f64; 3], [f64; 3]); 6] = [
        ([1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]),
        ([-1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0]),
        ([0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]),
        ([0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]),
        ([0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]),
        ([0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]),
    ];
    let mut m = TriMesh::default();
    for (fi, (n, u, v)) in faces.iter().enumerate() {
        let base = m.positions.len() as u32;
        let (cu, cv) = ((fi % 3) as f32 / 3.0, (fi / 3) as f32 / 2.0);
        for (su, sv) in [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
            let p = Point3::new(
                (n[0] + su * u[0] + sv * v[0]) * h[0],
                (n[1] + su * u[1] + sv * v[1]) * h[1],
                (n[2] + su * u[2] + sv * v[2]) * h[2],
            );
            m.positions.push(p);
            let uu = cu + (0.02 + 0.96 * (su as f32 + 1.0) / 2.0) / 3.0;
            let vv = cv + (0.02 + 0.96 * (sv as f32 + 1.0) / 2.0) / 2.0;
            m.uvs.push([uu, vv]);
        }
        m.indices.push([base, base + 1, base + 2]);
        m.indices.push([base, base + 2, base + 3]);
    }
    m
}

/// A surface of revolution about +z. `profile` lists (radius, z) pairs in
/// metres, walked with the solid on the left (e.g. from the bottom centre
/// outwards, up the side, back to the top centre). `segments` around.
/// UVs: u = angle / 2pi, v = normalised arc length along the profile,
/// both mapped into the atlas rectangle `uv_rect` = (u0, v0, u1, v1).
pub fn lathe(profile: &[(f64, f64)], segments: usize, uv_rect: [f32; 4]) -> TriMesh {
    let mut arc = vec![0.0];
    for w in profile.windows(2) {
        let d = ((w[1].0 - w[0].0).powi(2) + (w[1].1 - w[0].1).powi(2)).sqrt();
        arc.push(arc.last().copied().unwrap_or(0.0) + d);
    }
    let total = arc.last().copied().unwrap_or(1.0).max(1e-12);
    let mut m = TriMesh::default();
    let ring = segments + 1;
    for (i, &(r, z)) in profile.iter().enumerate() {
        for j in 0..ring {
            let a = j as f64 / segments as f64 * std::f64::consts::TAU;
            m.positions.push(Point3::new(r * a.cos(), r * a.sin(), z));
            let u = j as f32 / segments as f32;
            let v = (arc[i] / total) as f32;
            m.uvs.push([
                uv_rect[0] + (uv_rect[2] - uv_rect[0]) * u,
                uv_rect[1] + (uv_rect[3] - uv_rect[1]) * v,
            ]);
        }
    }
    for i in 0..profile.len() - 1 {
        for j in 0..segments {
            let a = (i * ring + j) as u32;
            let b = (i * ring + j + 1) as u32;
            let c = ((i + 1) * ring + j + 1) as u32;
            let d = ((i + 1) * ring + j) as u32;
            m.indices.push([a, b, c]);
            m.indices.push([a, c, d]);
        }
    }
    m
}

/// [`lathe`] with flat-mapped caps: a first or last profile segment that
/// is flat (constant z) and ends on the axis (r = 0: a bottom, a top or a
/// cup's inside floor) is
/// made a separate piece whose texture coordinates are a planar projection
/// along z ([`planar_uv`]) onto a square of `uv_rect` at the walls' texel
/// density (its diameter takes the fraction of the texture's width that
/// it is of the widest ring's circumference). The plain lathe mapping
/// (angle, profile length) squeezes the texture's whole width into the
/// cap's centre: a fan of ever finer wedges, minified by the renderer, whose
/// corners move with the view and bias tracking (the cup's inside floor
/// came out 3-12 mm high with it).
pub fn lathe_capped(profile: &[(f64, f64)], segments: usize, uv_rect: [f32; 4]) -> TriMesh {
    let n = profile.len();
    let first_cap = n >= 3 && profile[0].0 == 0.0 && profile[0].1 == profile[1].1;
    let last_cap = n >= 3 && profile[n - 1].0 == 0.0 && profile[n - 1].1 == profile[n - 2].1;
    let lo = usize::from(first_cap);
    let hi = n - usize::from(last_cap);
    let r_max = profile.iter().map(|p| p.0).fold(0.0, f64::max).max(1e-9);
    let w = uv_rect[2] - uv_rect[0];
    let h = uv_rect[3] - uv_rect[1];
    let cap = |seg: &[(f64, f64)]| {
        let mut m = lathe(seg, segments, uv_rect);
        let r = seg[0].0.max(seg[1].0).max(1e-9);
        let side = w * (r / (std::f64::consts::PI * r_max)) as f32;
        let (u0, v0) = (uv_rect[0] + 0.1 * w, uv_rect[1] + 0.1 * h);
        planar_uv(&mut m, r, [u0, v0, u0 + side, v0 + side]);
        m
    };
    // The walls keep the arc-length mapping over the whole profile, so
    // that their texture is what it was.
    let mut m = lathe(profile, segments, uv_rect);
    if first_cap || last_cap {
        let ring = segments + 1;
        let keep: Vec<[u32; 3]> = m
            .indices
            .iter()
            .copied()
            .filter(|t| {
                let row = t.iter().map(|&v| v as usize / ring).min().unwrap_or(0);
                row >= lo && row + 1 < hi
            })
            .collect();
        m.indices = keep;
        if first_cap {
            m.append(&cap(&profile[0..2]));
        }
        if last_cap {
            m.append(&cap(&profile[n - 2..n]));
        }
    }
    m
}

/// A closed ellipsoid with semi-axes `r` (metres) centred at `c`.
pub fn ellipsoid(c: [f64; 3], r: [f64; 3], segments: usize, uv_rect: [f32; 4]) -> TriMesh {
    let n = segments / 2;
    let profile: Vec<(f64, f64)> = (0..=n)
        .map(|i| {
            let t = -std::f64::consts::FRAC_PI_2 + std::f64::consts::PI * i as f64 / n as f64;
            (t.cos().max(0.0) * 1.0, t.sin())
        })
        .collect();
    let mut m = lathe(&profile, segments, uv_rect);
    for p in &mut m.positions {
        p.x = c[0] + p.x * r[0];
        p.y = c[1] + p.y * r[1];
        p.z = c[2] + p.z * r[2];
    }
    m
}

/// A closed tube of elliptical cross-section swept along a circular arc in
/// the x-z plane: arc centre `c`, arc radius `radius`, from angle `a0` to
/// `a1` (radians, measured from +x towards +z), cross-section semi-axes
/// `radial` (in the arc plane) and `across` (along y). Ends are capped.
#[allow(clippy::too_many_arguments)]
pub fn arc_tube(
    c: [f64; 3],
    radius: f64,
    a0: f64,
    a1: f64,
    radial: f64,
    across: f64,
    steps: usize,
    sides: usize,
    uv_rect: [f32; 4],
) -> TriMesh {
    let mut m = TriMesh::default();
    let ring = sides + 1;
    let centre_of = |a: f64| [c[0] + radius * a.cos(), c[1], c[2] + radius * a.sin()];
    for i in 0..=steps {
        let a = a0 + (a1 - a0) * i as f64 / steps as f64;
        let p = centre_of(a);
        let (er, ey) = ([a.cos(), 0.0, a.sin()], [0.0, 1.0, 0.0]);
        for j in 0..ring {
            let t = j as f64 / sides as f64 * std::f64::consts::TAU;
            let (cr, cy) = (radial * t.cos(), across * t.sin());
            m.positions.push(Point3::new(
                p[0] + cr * er[0] + cy * ey[0],
                p[1] + cr * er[1] + cy * ey[1],
                p[2] + cr * er[2] + cy * ey[2],
            ));
            let u = i as f32 / steps as f32;
            let v = j as f32 / sides as f32;
            m.uvs.push([
                uv_rect[0] + (uv_rect[2] - uv_rect[0]) * u,
                uv_rect[1] + (uv_rect[3] - uv_rect[1]) * v,
            ]);
        }
    }
    let sign = if a1 > a0 { 1.0 } else { -1.0 };
    for i in 0..steps {
        for j in 0..sides {
            let a = (i * ring + j) as u32;
            let b = (i * ring + j + 1) as u32;
            let cc = ((i + 1) * ring + j + 1) as u32;
            let d = ((i + 1) * ring + j) as u32;
            if sign > 0.0 {
                m.indices.push([a, cc, b]);
                m.indices.push([a, d, cc]);
            } else {
                m.indices.push([a, b, cc]);
                m.indices.push([a, cc, d]);
            }
        }
    }
    // Caps: a fan around each end's centre.
    for (end, outward) in [(0usize, -sign), (steps, sign)] {
        let a = a0 + (a1 - a0) * end as f64 / steps as f64;
        let p = centre_of(a);
        let ci = m.positions.len() as u32;
        m.positions.push(Point3::new(p[0], p[1], p[2]));
        m.uvs.push([uv_rect[0], uv_rect[1]]);
        for j in 0..sides {
            let v0 = (end * ring + j) as u32;
            let v1 = (end * ring + j + 1) as u32;
            if outward > 0.0 {
                m.indices.push([ci, v0, v1]);
            } else {
                m.indices.push([ci, v1, v0]);
            }
        }
    }
    if m.signed_volume() < 0.0 {
        for t in &mut m.indices {
            t.swap(1, 2);
        }
    }
    m
}

/// Translates a mesh in place.
pub fn translate(m: &mut TriMesh, d: [f64; 3]) {
    for p in &mut m.positions {
        p.x += d[0];
        p.y += d[1];
        p.z += d[2];
    }
}

/// Maps a mesh's UVs (assumed in 0..1) into the atlas rectangle.
pub fn remap_uv(m: &mut TriMesh, uv_rect: [f32; 4]) {
    for uv in &mut m.uvs {
        uv[0] = uv_rect[0] + (uv_rect[2] - uv_rect[0]) * uv[0];
        uv[1] = uv_rect[1] + (uv_rect[3] - uv_rect[1]) * uv[1];
    }
}

/// Sets every vertex's texture coordinates by planar projection along z:
/// the square of half-side `half_m` (metres) around the z axis maps onto
/// `uv_rect` (u0, v0, u1, v1).
pub fn planar_uv(m: &mut TriMesh, half_m: f64, uv_rect: [f32; 4]) {
    for (uv, p) in m.uvs.iter_mut().zip(&m.positions) {
        let u = ((p.x / half_m + 1.0) / 2.0) as f32;
        let v = ((p.y / half_m + 1.0) / 2.0) as f32;
        uv[0] = uv_rect[0] + (uv_rect[2] - uv_rect[0]) * u;
        uv[1] = uv_rect[1] + (uv_rect[3] - uv_rect[1]) * v;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lathe_capped_maps_flat_caps_at_one_texel_density_and_keeps_the_walls() {
        // A cup-like profile: outer bottom, wall, rim, inner wall, floor.
        let prof = [
            (0.0, 0.0),
            (0.04, 0.0),
            (0.04, 0.09),
            (0.035, 0.09),
            (0.035, 0.006),
            (0.0, 0.006),
        ];
        let rect = [0.0, 0.0, 1.0, 0.8];
        let plain = lathe(&prof, 64, rect);
        let capped = lathe_capped(&prof, 64, rect);
        // Same surface: same volume and triangle count.
        assert_eq!(plain.indices.len(), capped.indices.len());
        assert!((plain.signed_volume() - capped.signed_volume()).abs() < 1e-9);
        // Texture area per surface area of each triangle on the caps (z
        // of all three corners equal and one corner on the axis).
        let is_cap = |p: &[Point3; 3]| {
            (p[0].z - p[1].z).abs() < 1e-12
                && (p[0].z - p[2].z).abs() < 1e-12
                && p.iter().any(|q| q.x.hypot(q.y) < 1e-9)
        };
        let ratios = |m: &TriMesh| -> Vec<f64> {
            m.indices
                .iter()
                .filter_map(|t| {
                    let p = t.map(|i| m.positions[i as usize]);
                    let uv = t.map(|i| m.uvs[i as usize]);
                    let flat = is_cap(&p);
                    let area = (p[1] - p[0]).cross(&(p[2] - p[0])).norm() / 2.0;
                    if !flat || area < 1e-12 {
                        return None;
                    }
                    let (a, b) = (
                        [uv[1][0] - uv[0][0], uv[1][1] - uv[0][1]],
                        [uv[2][0] - uv[0][0], uv[2][1] - uv[0][1]],
                    );
                    Some(((a[0] * b[1] - a[1] * b[0]).abs() as f64 / 2.0) / area)
                })
                .collect()
        };
        let rc = ratios(&capped);
        assert_eq!(rc.len(), 2 * 64, "caps' triangles");
        let (lo, hi) = rc
            .iter()
            .fold((f64::INFINITY, 0.0f64), |(l, h), &r| (l.min(r), h.max(r)));
        assert!(hi / lo < 1.01, "capped density {lo}..{hi}");
        // Continuity: on the caps, corners at one point carry one uv. The
        // plain mapping gives the axis point a different u in every wedge,
        // a seam along every radius (the fan).
        let spread_at_axis = |m: &TriMesh| -> f32 {
            let uvs: Vec<[f32; 2]> = m
                .indices
                .iter()
                .filter(|t| is_cap(&t.map(|i| m.positions[i as usize])))
                .flat_map(|t| t.to_vec())
                .filter(|&i| {
                    let p = m.positions[i as usize];
                    p.x.hypot(p.y) < 1e-9 && p.z > 0.001
                })
                .map(|i| m.uvs[i as usize])
                .collect();
            let lo = uvs.iter().map(|u| u[0]).fold(f32::INFINITY, f32::min);
            let hi = uvs.iter().map(|u| u[0]).fold(f32::NEG_INFINITY, f32::max);
            hi - lo
        };
        assert!(
            spread_at_axis(&capped) < 1e-6,
            "{}",
            spread_at_axis(&capped)
        );
        assert!(spread_at_axis(&plain) > 0.9, "{}", spread_at_axis(&plain));
        // Walls: the capped mesh's wall triangles keep the plain uvs.
        let walls = |m: &TriMesh| -> Vec<[f32; 2]> {
            m.indices
                .iter()
                .filter(|t| {
                    let p = t.map(|i| m.positions[i as usize]);
                    !is_cap(&p)
                })
                .flat_map(|t| t.map(|i| m.uvs[i as usize]))
                .collect()
        };
        assert_eq!(walls(&plain), walls(&capped));
        // Cap density = wall density around the widest ring (u spans the
        // circumference over the rect's width).
        let wall = (rect[2] - rect[0]) as f64 / (std::f64::consts::TAU * 0.04);
        assert!(
            (rc[0] - wall * wall).abs() / (wall * wall) < 0.02,
            "{} vs {}",
            rc[0],
            wall * wall
        );
    }

    #[test]
    fn lathe_cylinder_volume() {
        let r = 0.03;
        let h = 0.1;
        let m = lathe(
            &[(0.0, 0.0), (r, 0.0), (r, h), (0.0, h)],
            128,
            [0.0, 0.0, 1.0, 1.0],
        );
        let v = std::f64::consts::PI * r * r * h;
        assert!(
            (m.signed_volume() - v).abs() / v < 0.01,
            "{}",
            m.signed_volume()
        );
    }

    #[test]
    fn ellipsoid_volume() {
        let m = ellipsoid([0.0; 3], [0.02, 0.03, 0.04], 64, [0.0, 0.0, 1.0, 1.0]);
        let v = 4.0 / 3.0 * std::f64::consts::PI * 0.02 * 0.03 * 0.04;
        assert!(
            (m.signed_volume() - v).abs() / v < 0.02,
            "{}",
            m.signed_volume()
        );
    }

    #[test]
    fn arc_tube_is_closed_and_outward() {
        let m = arc_tube(
            [0.0; 3],
            0.03,
            -1.5,
            1.5,
            0.004,
            0.006,
            24,
            16,
            [0.0, 0.0, 1.0, 1.0],
        );
        let v = std::f64::consts::PI * 0.004 * 0.006 * 0.03 * 3.0;
        assert!(
            (m.signed_volume() - v).abs() / v < 0.03,
            "{} vs {v}",
            m.signed_volume()
        );
    }
}
