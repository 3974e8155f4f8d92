//! Seeded procedural textures with rich, non-repeating detail (multi-scale
//! value noise, blobs, strokes, glyph rows and fine speckle), so that corner
//! features can be found and tracked anywhere on an object. sRGB 8-bit.

use image::{Rgb, RgbImage};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn hash_grid(rng_seed: u64, n: usize) -> Vec<f32> {
    let mut r = ChaCha8Rng::seed_from_u64(rng_seed);
    (0..n * n).map(|_| r.random::<f32>()).collect()
}

fn smooth(t: f32) -> f32 {
    t * t * (3.0 - 2.0 * t)
}

/// Bilinear value noise on an `n` x `n` lattice (non-periodic in practice:
/// the lattice spans the texture once), sampled at (x, y) in 0..1.
fn value_noise(grid: &[f32], n: usize, x: f32, y: f32) -> f32 {
    let fx = x * (n - 1) as f32;
    let fy = y * (n - 1) as f32;
    let (ix, iy) = ((fx as usize).min(n - 2), (fy as usize).min(n - 2));
    let (tx, ty) = (smooth(fx - ix as f32), smooth(fy - iy as f32));
    let g = |i: usize, j: usize| grid[j * n + i];
    let a = g(ix, iy) + (g(ix + 1, iy) - g(ix, iy)) * tx;
    let b = g(ix, iy + 1) + (g(ix + 1, iy + 1) - g(ix, iy + 1)) * tx;
    a + (b - a) * ty
}

fn hsv(h: f32, s: f32, v: f32) -> [f32; 3] {
    let h = (h.rem_euclid(1.0)) * 6.0;
    let i = h.floor() as i32;
    let f = h - i as f32;
    let (p, q, t) = (v * (1.0 - s), v * (1.0 - s * f), v * (1.0 - s * (1.0 - f)));
    match i {
        0 => [v, t, p],
        1 => [q, v, p],
        2 => [p, v, t],
        3 => [p, q, v],
        4 => [t, p, v],
        _ => [v, p, q],
    }
}

/// Generates a `size` x `size` texture from `seed`. Deterministic.
pub fn procedural_texture(seed: u64, size: u32) -> RgbImage {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let s = size as usize;
    let base_hue: f32 = rng.random();
    let octaves: Vec<(usize, Vec<f32>)> = [5usize, 11, 23, 47, 97]
        .iter()
        .enumerate()
        .map(|(k, &n)| {
            (
                n,
                hash_grid(seed.wrapping_mul(31).wrapping_add(k as u64), n),
            )
        })
        .collect();
    let hue_grid = hash_grid(seed ^ 0x9e37_79b9, 7);
    let mut buf = vec![[0f32; 3]; s * s];
    for y in 0..s {
        for x in 0..s {
            let (u, v) = (x as f32 / s as f32, y as f32 / s as f32);
            let mut val = 0.0;
            let mut amp = 0.5;
            for (n, g) in &octaves {
                val += amp * value_noise(g, *n, u, v);
                amp *= 0.55;
            }
            let hue = base_hue + 0.35 * (value_noise(&hue_grid, 7, u, v) - 0.5);
            buf[y * s + x] = hsv(hue, 0.55, 0.25 + 0.75 * val.clamp(0.0, 1.0));
        }
    }
    let blend = |buf: &mut Vec<[f32; 3]>, x: i64, y: i64, c: [f32; 3], a: f32| {
        if x >= 0 && y >= 0 && (x as usize) < s && (y as usize) < s {
            let p = &mut buf[y as usize * s + x as usize];
            for k in 0..3 {
                p[k] = p[k] * (1.0 - a) + c[k] * a;
            }
        }
    };
    // Blobs: random ellipses of varied size and colour.
    for _ in 0..90 {
        let (cx, cy) = (
            rng.random::<f32>() * s as f32,
            rng.random::<f32>() * s as f32,
        );
        let (rx, ry) = (
            4.0 + rng.random::<f32>() * s as f32 * 0.06,
            4.0 + rng.random::<f32>() * s as f32 * 0.06,
        );
        let ang: f32 = rng.random::<f32>() * std::f32::consts::PI;
        let c = hsv(rng.random(), 0.4 + 0.6 * rng.random::<f32>(), rng.random());
        let a = 0.5 + 0.5 * rng.random::<f32>();
        let r = rx.max(ry) as i64 + 1;
        for dy in -r..=r {
            for dx in -r..=r {
                let (fx, fy) = (dx as f32, dy as f32);
                let (px, py) = (
                    fx * ang.cos() + fy * ang.sin(),
                    -fx * ang.sin() + fy * ang.cos(),
                );
                if (px / rx).powi(2) + (py / ry).powi(2) <= 1.0 {
                    blend(&mut buf, cx as i64 + dx, cy as i64 + dy, c, a);
                }
            }
        }
    }
    // Strokes: random walks, dark or bright, 1-3 px wide.
    for _ in 0..70 {
        let (mut x, mut y) = (
            rng.random::<f32>() * s as f32,
            rng.random::<f32>() * s as f32,
        );
        let mut dir: f32 = rng.random::<f32>() * std::f32::consts::TAU;
        let w = 1 + (rng.random::<f32>() * 2.5) as i64;
        let c = if rng.random::<bool>() {
            [0.03, 0.03, 0.05]
        } else {
            [0.97, 0.96, 0.9]
        };
        for _ in 0..(20 + (rng.random::<f32>() * 80.0) as usize) {
            dir += (rng.random::<f32>() - 0.5) * 0.8;
            x += dir.cos() * 1.5;
            y += dir.sin() * 1.5;
            for dy in 0..w {
                for dx in 0..w {
                    blend(&mut buf, x as i64 + dx, y as i64 + dy, c, 0.9);
                }
            }
        }
    }
    // Glyph rows: little dark rectangles like printed text.
    for _ in 0..14 {
        let (x0, y0) = (
            rng.random::<f32>() * s as f32 * 0.8,
            rng.random::<f32>() * s as f32,
        );
        let gh = 4 + (rng.random::<f32>() * 6.0) as i64;
        let mut x = x0 as i64;
        let c = hsv(rng.random(), 0.8, 0.15);
        for _ in 0..(6 + (rng.random::<f32>() * 20.0) as usize) {
            let gw = 2 + (rng.random::<f32>() * gh as f32) as i64;
            if rng.random::<f32>() > 0.2 {
                for dy in 0..gh {
                    for dx in 0..gw {
                        if rng.random::<f32>() > 0.25 {
                            blend(&mut buf, x + dx, y0 as i64 + dy, c, 1.0);
                        }
                    }
                }
            }
            x += gw + 2;
        }
    }
    let mut img = RgbImage::new(size, size);
    for y in 0..s {
        for x in 0..s {
            let p = buf[y * s + x];
            // Fine speckle for high-frequency corners.
            let n = (rng.random::<f32>() - 0.5) * 0.08;
            let px = [
                ((p[0] + n).clamp(0.0, 1.0) * 255.0) as u8,
                ((p[1] + n).clamp(0.0, 1.0) * 255.0) as u8,
                ((p[2] + n).clamp(0.0, 1.0) * 255.0) as u8,
            ];
            img.put_pixel(x as u32, y as u32, Rgb(px));
        }
    }
    img
}

/// Mean colour of an image as linear-ish RGB in 0..1 (plain average of sRGB bytes).
pub fn mean_colour(img: &RgbImage) -> [f32; 3] {
    let mut acc = [0f64; 3];
    for p in img.pixels() {
        for (a, v) in acc.iter_mut().zip(p.0) {
            *a += v as f64;
        }
    }
    let n = (img.width() * img.height()).max(1) as f64 * 255.0;
    [
        (acc[0] / n) as f32,
        (acc[1] / n) as f32,
        (acc[2] / n) as f32,
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn deterministic_and_detailed() {
        let a = procedural_texture(3, 128);
        let b = procedural_texture(3, 128);
        assert_eq!(a.as_raw(), b.as_raw());
        let c = procedural_texture(4, 128);
        assert_ne!(a.as_raw(), c.as_raw());
        // Gradient energy: mean absolute horizontal difference of luminance.
        let mut g = 0.0;
        for y in 0..128 {
            for x in 1..128 {
                let l = |x: u32| a.get_pixel(x, y).0.iter().map(|&v| v as f64).sum::<f64>();
                g += (l(x) - l(x - 1)).abs();
            }
        }
        g /= 128.0 * 127.0 * 3.0;
        assert!(g > 5.0, "texture too flat: {g}");
    }
}
