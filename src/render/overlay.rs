//! Report overlays. 3-D primitives (points, line segments, quads, boxes,
//! normals) are drawn by the renderer into the scene with depth testing;
//! 2-D primitives (feature tracks, markers) are drawn onto finished images.
//! Colours are linear RGB + alpha in 0..1.

use bytemuck::{Pod, Zeroable};
use image::RgbImage;

use super::ViewCamera;
use crate::math::{Iso3, Point3, Vec3};

/// Red, as the paper's Fig. 11 draws model points.
pub const RED: [f32; 4] = [0.9, 0.05, 0.05, 1.0];
/// Blue, as the paper draws finger planes.
pub const BLUE: [f32; 4] = [0.05, 0.15, 0.9, 1.0];
/// Green.
pub const GREEN: [f32; 4] = [0.05, 0.75, 0.1, 1.0];
/// Yellow.
pub const YELLOW: [f32; 4] = [0.95, 0.85, 0.05, 1.0];

/// One overlay vertex: world position, normal (zero = unlit), colour.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct OverlayVertex {
    /// World position, m.
    pub position: [f32; 3],
    /// Face normal for lit primitives; zero for flat ones.
    pub normal: [f32; 3],
    /// Linear RGBA.
    pub colour: [f32; 4],
}

#[derive(Clone, Debug)]
enum Item {
    Points {
        points: Vec<Point3>,
        size_px: f64,
        colour: [f32; 4],
    },
    Segments {
        segments: Vec<(Point3, Point3)>,
        width_px: f64,
        colour: [f32; 4],
    },
    Quad {
        corners: [Point3; 4],
        colour: [f32; 4],
    },
    Boxes {
        world_from_box: Vec<Iso3>,
        half: Vec3,
        colour: [f32; 4],
    },
}

/// A list of 3-D primitives in the world frame, drawn over a rendered view.
#[derive(Clone, Debug, Default)]
pub struct Overlay {
    items: Vec<Item>,
}

impl Overlay {
    /// An empty overlay.
    pub fn new() -> Overlay {
        Overlay::default()
    }

    /// True when nothing has been added.
    pub fn is_empty(&self) -> bool {
        self.items.is_empty()
    }

    /// Points drawn as squares `size_px` pixels wide facing the camera.
    pub fn points(&mut self, points: &[Point3], colour: [f32; 4], size_px: f64) -> &mut Self {
        self.items.push(Item::Points {
            points: points.to_vec(),
            size_px,
            colour,
        });
        self
    }

    /// Line segments `width_px` pixels wide.
    pub fn segments(
        &mut self,
        segments: &[(Point3, Point3)],
        colour: [f32; 4],
        width_px: f64,
    ) -> &mut Self {
        self.items.push(Item::Segments {
            segments: segments.to_vec(),
            width_px,
            colour,
        });
        self
    }

    /// Oriented normals: a segment from each point along its (unit) normal,
    /// `length_m` long.
    pub fn normals(
        &mut self,
        points: &[(Point3, Vec3)],
        length_m: f64,
        colour: [f32; 4],
        width_px: f64,
    ) -> &mut Self {
        let segs: Vec<(Point3, Point3)> = points
            .iter()
            .map(|(p, n)| (*p, p + n.normalize() * length_m))
            .collect();
        self.segments(&segs, colour, width_px)
    }

    /// A filled planar quad, corners in order around it (alpha < 1 blends).
    pub fn quad(&mut self, corners: [Point3; 4], colour: [f32; 4]) -> &mut Self {
        self.items.push(Item::Quad { corners, colour });
        self
    }

    /// The outline of a quad: its four edges as segments.
    pub fn quad_outline(
        &mut self,
        corners: [Point3; 4],
        colour: [f32; 4],
        width_px: f64,
    ) -> &mut Self {
        let segs: Vec<(Point3, Point3)> =
            (0..4).map(|i| (corners[i], corners[(i + 1) % 4])).collect();
        self.segments(&segs, colour, width_px)
    }

    /// A rectangle of `size` (m, along its x and y axes) centred at the
    /// origin of `world_from_rect`, in its z = 0 plane: filled with
    /// `fill` (if any) and outlined with `edge`. Finger planes use this.
    pub fn rectangle(
        &mut self,
        world_from_rect: &Iso3,
        size: [f64; 2],
        fill: Option<[f32; 4]>,
        edge: [f32; 4],
        width_px: f64,
    ) -> &mut Self {
        let (hx, hy) = (size[0] / 2.0, size[1] / 2.0);
        let c = [(-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy)]
            .map(|(x, y)| world_from_rect * Point3::new(x, y, 0.0));
        if let Some(f) = fill {
            self.quad(c, f);
        }
        self.quad_outline(c, edge, width_px)
    }

    /// Axis-aligned cubes of side `size_m` at the given centres (voxels),
    /// shaded by face normal.
    pub fn voxels(&mut self, centres: &[Point3], size_m: f64, colour: [f32; 4]) -> &mut Self {
        self.items.push(Item::Boxes {
            world_from_box: centres
                .iter()
                .map(|c| Iso3::translation(c.x, c.y, c.z))
                .collect(),
            half: Vec3::repeat(size_m / 2.0),
            colour,
        });
        self
    }

    /// Expands the primitives into triangles for the given view (points
    /// and segments get their pixel sizes from the view's depth).
    pub fn triangles(&self, view: &ViewCamera) -> Vec<OverlayVertex> {
        let cam_from_world = view.world_from_cam.inverse();
        let f = view.intrinsics.fx.min(view.intrinsics.fy);
        let near = view.near_m;
        let v = |p: Point3, n: Vec3, c: [f32; 4]| OverlayVertex {
            position: [p.x as f32, p.y as f32, p.z as f32],
            normal: [n.x as f32, n.y as f32, n.z as f32],
            colour: c,
        };
        let mut out = Vec::new();
        let cam_x = view.world_from_cam.rotation * Vec3::x();
        let cam_y = view.world_from_cam.rotation * Vec3::y();
        let eye = Point3::from(view.world_from_cam.translation.vector);
        for item in &self.items {
            match item {
                Item::Points {
                    points,
                    size_px,
                    colour,
                } => {
                    for p in points {
                        let z = (cam_from_world * p).z;
                        if z <= near {
                            continue;
                        }
                        let h = size_px * 0.5 * z / f;
                        let (dx, dy) = (cam_x * h, cam_y * h);
                        let c = [p - dx - dy, p + dx - dy, p + dx + dy, p - dx + dy];
                        for i in [0, 1, 2, 0, 2, 3] {
                            out.push(v(c[i], Vec3::zeros(), *colour));
                        }
                    }
                }
                Item::Segments {
                    segments,
                    width_px,
                    colour,
                } => {
                    for (a, b) in segments {
                        let (za, zb) = ((cam_from_world * a).z, (cam_from_world * b).z);
                        if za <= near || zb <= near {
                            continue;
                        }
                        let d = b - a;
                        if d.norm() < 1e-12 {
                            continue;
                        }
                        let mid = Point3::from((a.coords + b.coords) * 0.5);
                        let side = d.cross(&(mid - eye));
                        if side.norm() < 1e-12 {
                            continue;
                        }
                        let side = side.normalize();
                        let (ha, hb) = (width_px * 0.5 * za / f, width_px * 0.5 * zb / f);
                        let c = [a - side * ha, a + side * ha, b + side * hb, b - side * hb];
                        for i in [0, 1, 2, 0, 2, 3] {
                            out.push(v(c[i], Vec3::zeros(), *colour));
                        }
                    }
                }
                Item::Quad { corners, colour } => {
                    for i in [0, 1, 2, 0, 2, 3] {
                        out.push(v(corners[i], Vec3::zeros(), *colour));
                    }
                }
                Item::Boxes {
                    world_from_box,
                    half,
                    colour,
                } => {
                    let cube = super::geometry::cuboid([half.x * 2.0, half.y * 2.0, half.z * 2.0]);
                    for w in world_from_box {
                        for cv in &cube.vertices {
                            let p = w * Point3::new(
                                cv.position[0] as f64,
                                cv.position[1] as f64,
                                cv.position[2] as f64,
                            );
                            let n = w * Vec3::new(
                                cv.normal[0] as f64,
                                cv.normal[1] as f64,
                                cv.normal[2] as f64,
                            );
                            out.push(v(p, n, *colour));
                        }
                    }
                }
            }
        }
        out
    }
}

/// 2-D drawing on finished images (pixel coordinates in the convention of
/// [`crate::math::camera`]: the centre of the top-left pixel is (0.5, 0.5)).
pub mod draw2d {
    use super::*;

    fn put(img: &mut RgbImage, x: i64, y: i64, c: [u8; 3]) {
        if x >= 0 && y >= 0 && (x as u32) < img.width() && (y as u32) < img.height() {
            img.put_pixel(x as u32, y as u32, image::Rgb(c));
        }
    }

    /// A one-pixel line from `a` to `b` (pixel coordinates).
    pub fn line(img: &mut RgbImage, a: [f64; 2], b: [f64; 2], c: [u8; 3]) {
        let (x0, y0) = ((a[0] - 0.5).round() as i64, (a[1] - 0.5).round() as i64);
        let (x1, y1) = ((b[0] - 0.5).round() as i64, (b[1] - 0.5).round() as i64);
        let (dx, dy) = ((x1 - x0).abs(), -(y1 - y0).abs());
        let (sx, sy) = (if x0 < x1 { 1 } else { -1 }, if y0 < y1 { 1 } else { -1 });
        let (mut x, mut y, mut err) = (x0, y0, dx + dy);
        let mut guard = 0;
        loop {
            put(img, x, y, c);
            if (x == x1 && y == y1) || guard > 100_000 {
                break;
            }
            guard += 1;
            let e2 = 2 * err;
            if e2 >= dy {
                err += dy;
                x += sx;
            }
            if e2 <= dx {
                err += dx;
                y += sy;
            }
        }
    }

    /// A circle outline of radius `r` pixels around `p`.
    pub fn circle(img: &mut RgbImage, p: [f64; 2], r: f64, c: [u8; 3]) {
        let n = ((r * 8.0).ceil() as usize).max(8);
        for i in 0..n {
            let a0 = i as f64 / n as f64 * std::f64::consts::TAU;
            let a1 = (i + 1) as f64 / n as f64 * std::f64::consts::TAU;
            line(
                img,
                [p[0] + r * a0.cos(), p[1] + r * a0.sin()],
                [p[0] + r * a1.cos(), p[1] + r * a1.sin()],
                c,
            );
        }
    }

    /// A `+` marker of half-size `r` pixels.
    pub fn cross(img: &mut RgbImage, p: [f64; 2], r: f64, c: [u8; 3]) {
        line(img, [p[0] - r, p[1]], [p[0] + r, p[1]], c);
        line(img, [p[0], p[1] - r], [p[0], p[1] + r], c);
    }

    /// Feature tracks: each a polyline of its past positions (green) ending
    /// in a circle at its newest position (red), as KLT demos show them.
    pub fn tracks(img: &mut RgbImage, tracks: &[Vec<[f64; 2]>]) {
        for t in tracks {
            for w in t.windows(2) {
                line(img, w[0], w[1], [40, 220, 40]);
            }
            if let Some(last) = t.last() {
                circle(img, *last, 3.0, [230, 30, 30]);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::camera::Intrinsics;

    #[test]
    fn points_are_sized_in_pixels_whatever_their_depth() {
        let view = ViewCamera::look_at(
            Point3::new(0.0, 0.0, 1.0),
            Point3::origin(),
            Vec3::y(),
            Intrinsics::default(),
            0.01,
        );
        let mut o = Overlay::new();
        o.points(&[Point3::origin(), Point3::new(0.0, 0.0, -1.0)], RED, 6.0);
        let tris = o.triangles(&view);
        assert_eq!(tris.len(), 12);
        let cam_from_world = view.world_from_cam.inverse();
        for q in tris.chunks(6) {
            let px: Vec<[f64; 2]> = q
                .iter()
                .map(|v| {
                    let p = cam_from_world
                        * Point3::new(
                            v.position[0] as f64,
                            v.position[1] as f64,
                            v.position[2] as f64,
                        );
                    view.intrinsics.project(&p).unwrap_or([0.0, 0.0])
                })
                .collect();
            let w = (px[1][0] - px[0][0]).abs().max((px[1][1] - px[0][1]).abs());
            assert!((w - 6.0).abs() < 1e-3, "point square is {w} px wide");
        }
    }

    #[test]
    fn tracks_draw_inside_the_image_only() {
        let mut img = RgbImage::new(20, 10);
        draw2d::tracks(&mut img, &[vec![[-5.0, 2.0], [30.0, 8.0]]]);
        let lit = img.pixels().filter(|p| p.0 != [0, 0, 0]).count();
        assert!(lit >= 20, "the track crosses the image: {lit} pixels");
    }
}
