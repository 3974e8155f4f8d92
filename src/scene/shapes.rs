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

#[cfg(test)]
mod tests {
    use super::*;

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
