//! KLT feature tracking: Shi-Tomasi corners (minimum eigenvalue of the
//! gradient structure tensor) in a window around the object, pyramidal
//! Lucas-Kanade tracking frame to frame (Bouguet's formulation, bilinear
//! interpolation), a forward-backward check, and replenishment as features
//! are lost (default 150 per image, as in the paper). Pixel coordinates use
//! the project's convention ([`crate::math::camera`]): the centre of the
//! top-left pixel is (0.5, 0.5).

use image::GrayImage;

/// A float grayscale image, row-major.
#[derive(Clone, Debug)]
pub struct FloatImage {
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
    /// Intensities (0-255 scale).
    pub data: Vec<f32>,
}

impl FloatImage {
    /// From an 8-bit image.
    pub fn from_gray(g: &GrayImage) -> FloatImage {
        FloatImage {
            width: g.width() as usize,
            height: g.height() as usize,
            data: g.as_raw().iter().map(|&v| v as f32).collect(),
        }
    }

    #[inline]
    fn at(&self, x: usize, y: usize) -> f32 {
        self.data[y * self.width + x]
    }

    /// Bilinear sample at array coordinates (x, y) = pixel centre at
    /// integer values; clamped at the border.
    #[inline]
    pub fn sample(&self, x: f32, y: f32) -> f32 {
        let xm = (self.width - 1) as f32;
        let ym = (self.height - 1) as f32;
        let x = x.clamp(0.0, xm);
        let y = y.clamp(0.0, ym);
        let x0 = x.floor() as usize;
        let y0 = y.floor() as usize;
        let x1 = (x0 + 1).min(self.width - 1);
        let y1 = (y0 + 1).min(self.height - 1);
        let (fx, fy) = (x - x0 as f32, y - y0 as f32);
        let a = self.at(x0, y0) * (1.0 - fx) + self.at(x1, y0) * fx;
        let b = self.at(x0, y1) * (1.0 - fx) + self.at(x1, y1) * fx;
        a * (1.0 - fy) + b * fy
    }

    /// For a window of 2 r + 1 rows and `cols` columns whose top-left
    /// sample is at array coordinates (x - r, y - r): the data index of the
    /// pixel at or left-above that sample and the bilinear weights (w00,
    /// w10, w01, w11) shared by every sample; `None` unless the window and
    /// its right and lower neighbours lie inside the image.
    #[inline]
    fn window(&self, x: f32, y: f32, r: i32, cols: usize) -> Option<(usize, [f32; 4])> {
        let (x0, y0) = (x.floor(), y.floor());
        let (fx, fy) = (x - x0, y - y0);
        let (xi, yi) = (x0 as i64 - r as i64, y0 as i64 - r as i64);
        let inside = xi >= 0
            && yi >= 0
            && xi + (cols as i64) < self.width as i64
            && yi + 2 * r as i64 + 1 < self.height as i64;
        inside.then(|| {
            (
                yi as usize * self.width + xi as usize,
                [
                    (1.0 - fx) * (1.0 - fy),
                    fx * (1.0 - fy),
                    (1.0 - fx) * fy,
                    fx * fy,
                ],
            )
        })
    }

    /// The patch of 2 r + 1 rows and `cols` columns whose top-left sample
    /// is at array coordinates (x - r, y - r), row-major, bilinearly
    /// interpolated: all samples share one fractional offset, so the
    /// weights are computed once (fast path when the patch lies inside;
    /// clamped samples otherwise).
    fn patch(&self, x: f32, y: f32, r: i32, cols: usize, out: &mut Vec<f32>) {
        let rows = (2 * r + 1) as usize;
        out.clear();
        out.resize(rows * cols, 0.0);
        let Some((first, [w00, w10, w01, w11])) = self.window(x, y, r, cols) else {
            for (k, o) in out.iter_mut().enumerate() {
                let (dx, dy) = ((k % cols) as f32 - r as f32, (k / cols) as f32 - r as f32);
                *o = self.sample(x + dx, y + dy);
            }
            return;
        };
        let w = self.width;
        for (row, o) in out.chunks_exact_mut(cols).enumerate() {
            let base = first + row * w;
            let a = &self.data[base..base + cols + 1];
            let b = &self.data[base + w..base + w + cols + 1];
            for i in 0..cols {
                o[i] = a[i] * w00 + a[i + 1] * w10 + b[i] * w01 + b[i + 1] * w11;
            }
        }
    }

    /// The LK mismatch vector (see [`mismatch`]) of the window of half size
    /// `r` centred on array coordinates (x, y) against the template `tpl`
    /// with gradients `gx`, `gy` (row-major, (2 r + 1)^2), sampled
    /// bilinearly on the fly; `None` if the window is not wholly inside the
    /// image. `lanes` is scratch space. Accumulates per window column, so
    /// that every row is one vectorisable pass.
    #[allow(clippy::too_many_arguments)]
    fn mismatch_inside(
        &self,
        x: f32,
        y: f32,
        r: i32,
        tpl: &[f32],
        gx: &[f32],
        gy: &[f32],
        lanes: &mut Vec<f32>,
    ) -> Option<(f32, f32)> {
        let side = (2 * r + 1) as usize;
        let n = side * side;
        if tpl.len() < n || gx.len() < n || gy.len() < n {
            return None;
        }
        let (first, [w00, w10, w01, w11]) = self.window(x, y, r, side)?;
        lanes.clear();
        lanes.resize(2 * side, 0.0);
        let (ax, ay) = lanes.split_at_mut(side);
        let w = self.width;
        for row in 0..side {
            let base = first + row * w;
            let a = &self.data[base..base + side + 1];
            let b = &self.data[base + w..base + w + side + 1];
            let k = row * side;
            let (t, ggx, ggy) = (&tpl[k..k + side], &gx[k..k + side], &gy[k..k + side]);
            for i in 0..side {
                let cur = a[i] * w00 + a[i + 1] * w10 + b[i] * w01 + b[i + 1] * w11;
                let e = t[i] - cur;
                ax[i] += e * ggx[i];
                ay[i] += e * ggy[i];
            }
        }
        Some((ax.iter().sum(), ay.iter().sum()))
    }

    /// Half-size image, smoothed with a [1 2 1] / 4 kernel in each direction
    /// (separable; borders repeat the edge pixels).
    fn half(&self) -> FloatImage {
        self.half_rows(0, (self.height / 2).max(1))
    }

    /// [`FloatImage::half`] computed only for the output rows `y0..y1`
    /// (the others are zero).
    fn half_rows(&self, y0: usize, y1: usize) -> FloatImage {
        let (w, h) = ((self.width / 2).max(1), (self.height / 2).max(1));
        let (sw, sh) = (self.width, self.height);
        let (y0, y1) = (y0.min(h), y1.clamp(y0.min(h), h));
        // Vertical pass at the even rows (whole rows: vectorisable), then
        // the horizontal pass at the even columns of those rows only.
        let mut tmp = vec![0f32; sw * h];
        for (y, out) in tmp.chunks_exact_mut(sw).enumerate().take(y1).skip(y0) {
            let c = 2 * y;
            let (u, m, d) = (c.saturating_sub(1), c.min(sh - 1), (c + 1).min(sh - 1));
            let (ru, rm, rd) = (
                &self.data[u * sw..(u + 1) * sw],
                &self.data[m * sw..(m + 1) * sw],
                &self.data[d * sw..(d + 1) * sw],
            );
            for x in 0..sw {
                out[x] = 0.25 * ru[x] + 0.5 * rm[x] + 0.25 * rd[x];
            }
        }
        let mut data = vec![0f32; w * h];
        let edge = |r: &[f32], x: usize| {
            let c = 2 * x;
            0.25 * r[c.saturating_sub(1)] + 0.5 * r[c.min(sw - 1)] + 0.25 * r[(c + 1).min(sw - 1)]
        };
        for (r, t) in tmp
            .chunks_exact(sw)
            .zip(data.chunks_exact_mut(w))
            .take(y1)
            .skip(y0)
        {
            // Interior columns need no clamping.
            let inner = ((sw - 1) / 2).min(w);
            for x in 1..inner {
                t[x] = 0.25 * r[2 * x - 1] + 0.5 * r[2 * x] + 0.25 * r[2 * x + 1];
            }
            t[0] = edge(r, 0);
            let from = inner.max(1);
            for (x, o) in t.iter_mut().enumerate().skip(from) {
                *o = edge(r, x);
            }
        }
        FloatImage {
            width: w,
            height: h,
            data,
        }
    }
}

/// The rows [lo, hi) of the next coarser level that the rows [lo, hi) of
/// a level `height` rows high determine: output row y reads input rows
/// 2y - 1 ..= 2y + 1, the edge rows repeated at the image's borders.
fn coarser_band(lo: usize, hi: usize, height: usize) -> (usize, usize) {
    let next = (height / 2).max(1);
    let lo = if lo == 0 { 0 } else { lo.div_ceil(2) + 1 };
    let hi = if hi >= height {
        next
    } else {
        hi.saturating_sub(1) / 2
    };
    (lo, hi)
}

/// An image pyramid: level 0 is the full image.
#[derive(Clone, Debug)]
pub struct Pyramid {
    /// Levels, finest first.
    pub levels: Vec<FloatImage>,
}

impl Pyramid {
    /// Builds `n` levels (at least 1).
    pub fn new(g: &GrayImage, n: usize) -> Pyramid {
        let mut levels = vec![FloatImage::from_gray(g)];
        while levels.len() < n.max(1) {
            let next = levels[levels.len() - 1].half();
            if next.width < 16 || next.height < 16 {
                break;
            }
            levels.push(next);
        }
        Pyramid { levels }
    }

    /// [`Pyramid::new`] computed only in the rows `rows` = [y0, y1) of the
    /// full image (pixels) and as much of the coarser levels as they
    /// support: within those rows (at each coarser level, half of them and
    /// a row less at an edge of the band inside the image) the levels
    /// equal [`Pyramid::new`]'s; the other rows are zero. For work that
    /// stays inside a band of the image (the dense stage's object), at a
    /// fraction of the cost.
    pub fn new_rows(g: &GrayImage, n: usize, rows: [usize; 2]) -> Pyramid {
        let (w, h) = (g.width() as usize, g.height() as usize);
        let (y0, y1) = (rows[0].min(h), rows[1].clamp(rows[0].min(h), h));
        let mut data = vec![0f32; w * h];
        for (o, &v) in data[y0 * w..y1 * w]
            .iter_mut()
            .zip(&g.as_raw()[y0 * w..y1 * w])
        {
            *o = v as f32;
        }
        let mut levels = vec![FloatImage {
            width: w,
            height: h,
            data,
        }];
        let (mut lo, mut hi) = (y0, y1);
        while levels.len() < n.max(1) {
            (lo, hi) = coarser_band(lo, hi, levels[levels.len() - 1].height);
            let next = levels[levels.len() - 1].half_rows(lo, hi.max(lo));
            if next.width < 16 || next.height < 16 {
                break;
            }
            levels.push(next);
        }
        Pyramid { levels }
    }
}

/// The tracker's pyramids cover the object window's and the tracks' rows
/// and this many pixels above and below, px: a track moves a few pixels
/// per frame, and LK's window at the coarsest of three levels reaches
/// 4 x 8 px round it.
const TRACK_BAND_MARGIN_PX: f32 = 64.0;

/// Settings of the tracker.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct KltConfig {
    /// Features kept per image. Default 150 (the paper).
    pub max_features: usize,
    /// New corners need at least this score relative to the best corner.
    /// Default 0.01: the object window's best corners are on the bright,
    /// busy parts of the texture, and at 0.05 the darker or plainer faces
    /// (the stapler's sides, the box's shaded faces) got none, so the
    /// dense patches, which are triangles of tracked features, did not
    /// reach them. Measured, three stations, seeds 1 and 2: completeness
    /// of the stapler 60.4 -> 71.5 and 56.4 -> 68.0 %, of the box 78.8 ->
    /// 83.3 and 77.1 -> 81.2 %, the toy -2.4 and -1.5 points, the others
    /// within 1-3 points.
    pub quality: f32,
    /// Least distance between features, pixels. Default 8.
    pub min_distance: f32,
    /// Half size of the LK window, pixels (window 2 r + 1). Default 7
    /// (15 x 15).
    pub half_window: usize,
    /// Pyramid levels. Default 3.
    pub levels: usize,
    /// LK iterations per level. Default 20.
    pub iterations: usize,
    /// LK stops iterating at full resolution when the update is below
    /// this, px (at coarser levels, which only seed the finer ones, below
    /// four times this). Default 0.01.
    pub epsilon_px: f32,
    /// Forward-backward error above which a track is dropped, pixels.
    /// Default 0.5.
    pub fb_threshold: f32,
    /// Smallest eigenvalue of the window's gradient matrix per pixel
    /// (intensity levels squared per pixel squared) for LK to trust it.
    /// Default 1.0: below it the window is an edge or flat (aperture problem).
    pub min_eigen: f32,
    /// Pyramid levels searched for a track that has a motion prediction
    /// (its last frame-to-frame motion; the backward check starts from the
    /// reversed prediction): the search starts at level `predicted_levels -
    /// 1` from the prediction, and falls back to the whole pyramid if that
    /// fails or ends farther than [`KltConfig::prediction_tolerance_px`]
    /// from the prediction. 0 searches every level. Default 2: along the
    /// observation path a track's motion changes by well under a pixel
    /// between frames, so the coarsest level (which only finds motions of
    /// up to ~4 window radii) costs time and changes nothing.
    pub predicted_levels: usize,
    /// A search from a prediction that moves farther than this from it,
    /// px, is redone over the whole pyramid (the prediction was poor: the
    /// arm accelerating, a track at an occlusion edge). Default 0.5: at
    /// 1.0 one wrong track on the box (consistent both ways from its
    /// prediction) survived the forward-backward check and tripled the
    /// factorisation's shape error; at 0.5 the search is redone for about
    /// one track in ten.
    pub prediction_tolerance_px: f32,
}

impl Default for KltConfig {
    fn default() -> Self {
        Self {
            max_features: 150,
            quality: 0.01,
            min_distance: 8.0,
            half_window: 7,
            levels: 3,
            iterations: 20,
            epsilon_px: 0.01,
            fb_threshold: 0.5,
            min_eigen: 1.0,
            predicted_levels: 2,
            prediction_tolerance_px: 0.5,
        }
    }
}

/// Shi-Tomasi corners inside `roi` = [x0, y0, x1, y1] (pixels), strongest
/// first, at least `min_distance` apart and from `avoid`, at most `max`.
/// Returns pixel coordinates (pixel-centre convention).
pub fn good_features(
    img: &FloatImage,
    roi: [f32; 4],
    max: usize,
    quality: f32,
    min_distance: f32,
    avoid: &[[f32; 2]],
) -> Vec<[f32; 2]> {
    let (w, h) = (img.width, img.height);
    if w < 8 || h < 8 || max == 0 {
        return Vec::new();
    }
    let x0 = (roi[0].max(3.0) as usize).min(w - 3);
    let y0 = (roi[1].max(3.0) as usize).min(h - 3);
    let x1 = (roi[2].min((w - 3) as f32) as usize).max(x0);
    let y1 = (roi[3].min((h - 3) as f32) as usize).max(y0);
    // Gradient products summed over a 5 x 5 window, min eigenvalue.
    let (cw, ch) = (x1 - x0, y1 - y0);
    if cw == 0 || ch == 0 {
        return Vec::new();
    }
    // One pass down the window: the gradient products (central
    // differences) of each row go into a ring of the last five rows, whose
    // column sums are kept running; five columns of those sums are the
    // 5 x 5 box sums of the row two above, whose minimum eigenvalue is
    // its score (zero within 2 pixels of the window's border).
    let mut score = vec![0f32; cw * ch];
    let mut ring = vec![0f32; 5 * 3 * cw];
    let mut cols = vec![0f32; 3 * cw];
    for y in 0..ch {
        let py = y + y0;
        let mid = &img.data[py * w + x0 - 1..py * w + x1 + 1];
        let up = &img.data[(py - 1) * w + x0..(py - 1) * w + x1];
        let down = &img.data[(py + 1) * w + x0..(py + 1) * w + x1];
        let slot = &mut ring[(y % 5) * 3 * cw..(y % 5 + 1) * 3 * cw];
        let (cxx, rest) = cols.split_at_mut(cw);
        let (cxy, cyy) = rest.split_at_mut(cw);
        let (rxx, rest) = slot.split_at_mut(cw);
        let (rxy, ryy) = rest.split_at_mut(cw);
        for x in 0..cw {
            let ix = (mid[x + 2] - mid[x]) * 0.5;
            let iy = (down[x] - up[x]) * 0.5;
            let (pxx, pxy, pyy) = (ix * ix, ix * iy, iy * iy);
            // The row leaving the ring (zero for the first five).
            cxx[x] += pxx - rxx[x];
            cxy[x] += pxy - rxy[x];
            cyy[x] += pyy - ryy[x];
            rxx[x] = pxx;
            rxy[x] = pxy;
            ryy[x] = pyy;
        }
        if y < 4 || cw < 5 {
            continue;
        }
        let out = &mut score[(y - 2) * cw..(y - 1) * cw];
        for x in 2..cw - 2 {
            let a = cxx[x - 2] + cxx[x - 1] + cxx[x] + cxx[x + 1] + cxx[x + 2];
            let b = cxy[x - 2] + cxy[x - 1] + cxy[x] + cxy[x + 1] + cxy[x + 2];
            let c = cyy[x - 2] + cyy[x - 1] + cyy[x] + cyy[x + 1] + cyy[x + 2];
            let tr = (a + c) * 0.5;
            out[x] = tr - ((a - c) * (a - c) * 0.25 + b * b).sqrt();
        }
    }
    let best = score.iter().copied().fold(0f32, f32::max);
    if best <= 0.0 {
        return Vec::new();
    }
    let thr = best * quality;
    let mut cand: Vec<(f32, usize, usize)> = Vec::new();
    for y in 3..ch.saturating_sub(3) {
        for x in 3..cw.saturating_sub(3) {
            let s = score[y * cw + x];
            if s < thr {
                continue;
            }
            // 3 x 3 local maximum.
            let mut is_max = true;
            'n: for dy in -1i32..=1 {
                for dx in -1i32..=1 {
                    if (dx, dy) != (0, 0)
                        && score[((y as i32 + dy) as usize) * cw + (x as i32 + dx) as usize] > s
                    {
                        is_max = false;
                        break 'n;
                    }
                }
            }
            if is_max {
                cand.push((s, x + x0, y + y0));
            }
        }
    }
    cand.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.2.cmp(&b.2)).then(a.1.cmp(&b.1)));
    let d2 = min_distance * min_distance;
    // The points to keep away from (the alive tracks, then the corners
    // taken), bucketed in cells of `min_distance` over the window and a
    // cell around it: a point nearer than `min_distance` lies in one of
    // the 3 x 3 cells round a candidate's. (A low `quality` gives
    // thousands of candidates; checking each against every track cost
    // more than the rest of the detection.)
    let cell = min_distance.max(1.0);
    let (gx0, gy0) = (x0 as f32 - cell, y0 as f32 - cell);
    let gw = ((x1 as f32 + cell - gx0) / cell).ceil() as usize + 1;
    let gh = ((y1 as f32 + cell - gy0) / cell).ceil() as usize + 1;
    let mut taken: Vec<Vec<[f32; 2]>> = vec![Vec::new(); gw * gh];
    let cell_of = |p: &[f32; 2]| -> Option<(usize, usize)> {
        let (fx, fy) = ((p[0] - gx0) / cell, (p[1] - gy0) / cell);
        (fx >= 0.0 && fy >= 0.0 && (fx as usize) < gw && (fy as usize) < gh)
            .then_some((fx as usize, fy as usize))
    };
    for q in avoid {
        if let Some((cx, cy)) = cell_of(q) {
            taken[cy * gw + cx].push(*q);
        }
    }
    let mut out: Vec<[f32; 2]> = Vec::new();
    for (_, x, y) in cand {
        let p = [x as f32 + 0.5, y as f32 + 0.5];
        let Some((cx, cy)) = cell_of(&p) else {
            continue;
        };
        let far = |q: &[f32; 2]| (q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2) >= d2;
        let mut clear = true;
        'cells: for ny in cy.saturating_sub(1)..=(cy + 1).min(gh - 1) {
            for nx in cx.saturating_sub(1)..=(cx + 1).min(gw - 1) {
                if !taken[ny * gw + nx].iter().all(far) {
                    clear = false;
                    break 'cells;
                }
            }
        }
        if clear {
            out.push(p);
            taken[cy * gw + cx].push(p);
            if out.len() >= max {
                break;
            }
        }
    }
    out
}

/// Tracks `pts` (pixel coordinates) from `prev` to `next`; `None` where
/// tracking failed (flat window, left the image, no convergence).
pub fn track(
    prev: &Pyramid,
    next: &Pyramid,
    pts: &[[f32; 2]],
    cfg: &KltConfig,
) -> Vec<Option<[f32; 2]>> {
    track_from(prev, next, pts, None, cfg)
}

/// [`track`] from predicted displacements (pixels, one per point; a
/// non-finite one, or `guess` None, is no prediction: the whole pyramid
/// from zero). A predicted point is searched from its prediction over the
/// finer [`KltConfig::predicted_levels`] levels, and over the whole
/// pyramid (from the prediction) if that fails or ends more than
/// [`KltConfig::prediction_tolerance_px`] from it. The answer is still the
/// local optimum found by LK.
pub fn track_from(
    prev: &Pyramid,
    next: &Pyramid,
    pts: &[[f32; 2]],
    guess: Option<&[[f32; 2]]>,
    cfg: &KltConfig,
) -> Vec<Option<[f32; 2]>> {
    let nl = prev.levels.len().min(next.levels.len());
    let r = cfg.half_window as i32;
    let mut ext = Vec::new();
    let mut cur = Vec::new();
    let (mut tpl, mut gx, mut gy) = (Vec::new(), Vec::new(), Vec::new());
    let mut lanes = Vec::new();
    let mut one = |p: &[f32; 2], g0: [f32; 2], start: usize| -> Option<[f32; 2]> {
        // Array coordinates (pixel centre at integers).
        let (px, py) = (p[0] - 0.5, p[1] - 0.5);
        // The guess at the starting level.
        let top = (1u32 << start) as f32;
        let mut g = [g0[0] / top, g0[1] / top];
        for lvl in (0..=start).rev() {
            let s = (1u32 << lvl) as f32;
            let (ux, uy) = (px / s, py / s);
            let a = &prev.levels[lvl];
            let b = &next.levels[lvl];
            // Template with a one-pixel border, gradients by central
            // differences on it.
            let side = (2 * r + 1) as usize;
            let big = side + 2;
            a.patch(ux, uy, r + 1, big, &mut ext);
            let n = side * side;
            tpl.clear();
            gx.clear();
            gy.clear();
            for j in 1..=side {
                let (up, mid, down) = (
                    &ext[(j - 1) * big..j * big],
                    &ext[j * big..(j + 1) * big],
                    &ext[(j + 1) * big..(j + 2) * big],
                );
                tpl.extend_from_slice(&mid[1..=side]);
                gx.extend(
                    mid[2..side + 2]
                        .iter()
                        .zip(&mid[..side])
                        .map(|(r, l)| (r - l) * 0.5),
                );
                gy.extend(
                    down[1..=side]
                        .iter()
                        .zip(&up[1..=side])
                        .map(|(d, u)| (d - u) * 0.5),
                );
            }
            let (sxx, sxy, syy) = structure(&gx, &gy);
            let det = sxx * syy - sxy * sxy;
            let min_eig = ((sxx + syy) - ((sxx - syy).powi(2) + 4.0 * sxy * sxy).sqrt()) * 0.5;
            // The aperture test at full resolution; coarse levels only
            // need a solvable system.
            if det.abs() < 1e-6 || (lvl == 0 && min_eig / (n as f32) < cfg.min_eigen) {
                return None;
            }
            let mut v = [0f32, 0f32];
            // Coarse levels only seed the finer ones: they stop at a
            // four times larger step (0.04 px at the default).
            let eps = if lvl > 0 {
                cfg.epsilon_px * 4.0
            } else {
                cfg.epsilon_px
            };
            let eps2 = eps * eps;
            for _ in 0..cfg.iterations {
                let (qx, qy) = (ux + g[0] + v[0], uy + g[1] + v[1]);
                let (bx, by) = match b.mismatch_inside(qx, qy, r, &tpl, &gx, &gy, &mut lanes) {
                    Some(m) => m,
                    None => {
                        b.patch(qx, qy, r, side, &mut cur);
                        mismatch(&tpl, &cur, &gx, &gy)
                    }
                };
                let dvx = (syy * bx - sxy * by) / det;
                let dvy = (sxx * by - sxy * bx) / det;
                v[0] += dvx;
                v[1] += dvy;
                if dvx * dvx + dvy * dvy < eps2 {
                    break;
                }
            }
            if lvl > 0 {
                g = [2.0 * (g[0] + v[0]), 2.0 * (g[1] + v[1])];
            } else {
                g = [g[0] + v[0], g[1] + v[1]];
            }
        }
        let q = [px + g[0] + 0.5, py + g[1] + 0.5];
        let (w, h) = (next.levels[0].width as f32, next.levels[0].height as f32);
        (q[0].is_finite()
            && q[1].is_finite()
            && q[0] >= r as f32
            && q[1] >= r as f32
            && q[0] <= w - r as f32
            && q[1] <= h - r as f32)
            .then_some(q)
    };
    let all = nl.saturating_sub(1);
    let short = match cfg.predicted_levels {
        0 => all,
        k => (k - 1).min(all),
    };
    let tol2 = cfg.prediction_tolerance_px * cfg.prediction_tolerance_px;
    pts.iter()
        .enumerate()
        .map(|(i, p)| {
            match guess
                .and_then(|g| g.get(i))
                .filter(|g| g[0].is_finite() && g[1].is_finite())
            {
                // From the prediction over the finer levels; the whole
                // pyramid if that fails.
                Some(&g) if short < all => one(p, g, short)
                    .filter(|q| {
                        let (dx, dy) = (q[0] - p[0] - g[0], q[1] - p[1] - g[1]);
                        dx * dx + dy * dy <= tol2
                    })
                    .or_else(|| one(p, g, all)),
                Some(&g) => one(p, g, all),
                None => one(p, [0.0, 0.0], all),
            }
        })
        .collect()
}

/// The image mismatch vector of one LK step: sum over the window of
/// (template - current) times the template's x and y gradients. Summed in
/// eight independent lanes so that the compiler can use SIMD.
#[inline]
fn mismatch(tpl: &[f32], cur: &[f32], gx: &[f32], gy: &[f32]) -> (f32, f32) {
    const L: usize = 8;
    let n = tpl.len().min(cur.len()).min(gx.len()).min(gy.len());
    let (mut ax, mut ay) = ([0f32; L], [0f32; L]);
    let m = n / L * L;
    for ((t, c), (x, y)) in tpl[..m]
        .chunks_exact(L)
        .zip(cur[..m].chunks_exact(L))
        .zip(gx[..m].chunks_exact(L).zip(gy[..m].chunks_exact(L)))
    {
        for i in 0..L {
            let e = t[i] - c[i];
            ax[i] += e * x[i];
            ay[i] += e * y[i];
        }
    }
    let (mut bx, mut by): (f32, f32) = (ax.iter().sum(), ay.iter().sum());
    for k in m..n {
        let e = tpl[k] - cur[k];
        bx += e * gx[k];
        by += e * gy[k];
    }
    (bx, by)
}

/// The window's gradient structure tensor (sum gx^2, sum gx gy, sum gy^2),
/// summed in eight lanes like [`mismatch`].
#[inline]
fn structure(gx: &[f32], gy: &[f32]) -> (f32, f32, f32) {
    const L: usize = 8;
    let n = gx.len().min(gy.len());
    let m = n / L * L;
    let (mut a, mut b, mut c) = ([0f32; L], [0f32; L], [0f32; L]);
    for (x, y) in gx[..m].chunks_exact(L).zip(gy[..m].chunks_exact(L)) {
        for i in 0..L {
            a[i] += x[i] * x[i];
            b[i] += x[i] * y[i];
            c[i] += y[i] * y[i];
        }
    }
    let (mut sa, mut sb, mut sc): (f32, f32, f32) =
        (a.iter().sum(), b.iter().sum(), c.iter().sum());
    for k in m..n {
        sa += gx[k] * gx[k];
        sb += gx[k] * gy[k];
        sc += gy[k] * gy[k];
    }
    (sa, sb, sc)
}

/// One feature track: its id and its positions by frame.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Track {
    /// Unique id.
    pub id: usize,
    /// (frame index, pixel position) in order.
    pub points: Vec<(usize, [f32; 2])>,
    /// Still being tracked.
    pub alive: bool,
}

/// The tracker's state over a sequence.
#[derive(Clone, Debug)]
pub struct Tracker {
    /// Settings.
    pub cfg: KltConfig,
    /// All tracks, alive and lost.
    pub tracks: Vec<Track>,
    prev: Option<(usize, Pyramid)>,
}

/// What one frame did to the tracks.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct FrameStats {
    /// Tracks carried into this frame.
    pub tracked: usize,
    /// Tracks lost in this frame (failed or forward-backward check).
    pub lost: usize,
    /// New features detected.
    pub added: usize,
}

impl Tracker {
    /// A tracker with no tracks.
    pub fn new(cfg: KltConfig) -> Tracker {
        Tracker {
            cfg,
            tracks: Vec::new(),
            prev: None,
        }
    }

    /// Tracks alive features into frame `index` and replenishes them inside
    /// `roi` ([x0, y0, x1, y1] pixels; the whole image if None).
    pub fn process(&mut self, index: usize, gray: &GrayImage, roi: Option<[f32; 4]>) -> FrameStats {
        // With a window, the pyramid is built over the rows that the
        // window and the alive tracks span, and a margin: all that the
        // tracking and the detection read.
        let pyr = match roi {
            Some(r) => {
                let (lo, hi) = self
                    .tracks
                    .iter()
                    .filter(|t| t.alive)
                    .filter_map(|t| t.points.last())
                    .fold((r[1], r[3]), |(lo, hi), p| (lo.min(p.1[1]), hi.max(p.1[1])));
                let band = [
                    (lo - TRACK_BAND_MARGIN_PX).max(0.0) as usize,
                    (hi + TRACK_BAND_MARGIN_PX).max(0.0) as usize + 1,
                ];
                Pyramid::new_rows(gray, self.cfg.levels, band)
            }
            None => Pyramid::new(gray, self.cfg.levels),
        };
        let mut stats = FrameStats::default();
        if let Some((_, prev)) = &self.prev {
            let alive: Vec<usize> = (0..self.tracks.len())
                .filter(|&i| self.tracks[i].alive)
                .collect();
            let pts: Vec<[f32; 2]> = alive
                .iter()
                .map(|&i| {
                    self.tracks[i]
                        .points
                        .last()
                        .map(|p| p.1)
                        .unwrap_or([0.0, 0.0])
                })
                .collect();
            // Each track's last motion predicts this frame's (the camera
            // moves smoothly); a track born in the last frame has none.
            let guess: Vec<[f32; 2]> = alive
                .iter()
                .map(|&i| {
                    let p = &self.tracks[i].points;
                    match p.len() {
                        n if n >= 2 && p[n - 2].0 + 1 == p[n - 1].0 => {
                            [p[n - 1].1[0] - p[n - 2].1[0], p[n - 1].1[1] - p[n - 2].1[1]]
                        }
                        // No prediction: the whole pyramid from zero motion.
                        _ => [f32::NAN, f32::NAN],
                    }
                })
                .collect();
            let fwd = track_from(prev, &pyr, &pts, Some(&guess), &self.cfg);
            // Back only what went forward.
            let ok: Vec<[f32; 2]> = fwd.iter().flatten().copied().collect();
            let back_guess: Vec<[f32; 2]> = fwd
                .iter()
                .zip(&guess)
                .filter(|(f, _)| f.is_some())
                .map(|(_, g)| [-g[0], -g[1]])
                .collect();
            let mut back = track_from(&pyr, prev, &ok, Some(&back_guess), &self.cfg).into_iter();
            for (k, &i) in alive.iter().enumerate() {
                let b = fwd[k].and_then(|_| back.next().flatten());
                let good = match (fwd[k], b) {
                    (Some(q), Some(b)) => {
                        let e = ((b[0] - pts[k][0]).powi(2) + (b[1] - pts[k][1]).powi(2)).sqrt();
                        (e <= self.cfg.fb_threshold).then_some(q)
                    }
                    _ => None,
                };
                match good {
                    Some(q) => {
                        self.tracks[i].points.push((index, q));
                        stats.tracked += 1;
                    }
                    None => {
                        self.tracks[i].alive = false;
                        stats.lost += 1;
                    }
                }
            }
        }
        let alive_pts: Vec<[f32; 2]> = self
            .tracks
            .iter()
            .filter(|t| t.alive)
            .filter_map(|t| t.points.last().map(|p| p.1))
            .collect();
        let want = self.cfg.max_features.saturating_sub(alive_pts.len());
        if want > 0 {
            let (w, h) = (gray.width() as f32, gray.height() as f32);
            let roi = roi.unwrap_or([0.0, 0.0, w, h]);
            let new = good_features(
                &pyr.levels[0],
                roi,
                want,
                self.cfg.quality,
                self.cfg.min_distance,
                &alive_pts,
            );
            stats.added = new.len();
            for p in new {
                let id = self.tracks.len();
                self.tracks.push(Track {
                    id,
                    points: vec![(index, p)],
                    alive: true,
                });
            }
        }
        self.prev = Some((index, pyr));
        stats
    }

    /// The positions of the alive tracks in the latest frame.
    pub fn alive(&self) -> Vec<&Track> {
        self.tracks.iter().filter(|t| t.alive).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn blobs(dx: f32, dy: f32) -> GrayImage {
        GrayImage::from_fn(160, 120, |x, y| {
            let (x, y) = (x as f32 + 0.5 - dx, y as f32 + 0.5 - dy);
            let v = 128.0
                + 60.0 * ((x * 0.21).sin() * (y * 0.17).cos())
                + 40.0 * ((x * 0.05 + y * 0.08).sin());
            image::Luma([v.clamp(0.0, 255.0) as u8])
        })
    }

    #[test]
    fn a_pyramid_of_a_band_of_rows_equals_the_whole_one_inside_the_band() {
        let g = blobs(0.3, 0.7);
        let full = Pyramid::new(&g, 3);
        for rows in [[0, 120], [17, 83], [40, 41], [90, 200]] {
            let band = Pyramid::new_rows(&g, 3, rows);
            assert_eq!(band.levels.len(), full.levels.len());
            let (mut lo, mut hi) = (rows[0].min(120), rows[1].min(120));
            for (l, (b, f)) in band.levels.iter().zip(&full.levels).enumerate() {
                assert_eq!((b.width, b.height), (f.width, f.height));
                for y in 0..f.height {
                    let (rb, rf) = (
                        &b.data[y * b.width..(y + 1) * b.width],
                        &f.data[y * f.width..(y + 1) * f.width],
                    );
                    if (lo..hi).contains(&y) {
                        assert_eq!(rb, rf, "level {l} row {y} of band {rows:?}");
                    } else {
                        assert!(
                            rb.iter().all(|v| *v == 0.0),
                            "level {l} row {y} outside {rows:?}"
                        );
                    }
                }
                (lo, hi) = coarser_band(lo, hi, f.height);
            }
        }
        // The whole image as the band is the whole pyramid.
        let whole = Pyramid::new_rows(&g, 3, [0, 120]);
        for (b, f) in whole.levels.iter().zip(&full.levels) {
            assert_eq!(b.data, f.data);
        }
    }

    #[test]
    fn lk_recovers_a_known_subpixel_shift() {
        let (a, b) = (blobs(0.0, 0.0), blobs(2.3, -1.6));
        let cfg = KltConfig::default();
        let pa = Pyramid::new(&a, 3);
        let pb = Pyramid::new(&b, 3);
        let pts = good_features(
            &pa.levels[0],
            [20.0, 20.0, 140.0, 100.0],
            40,
            0.01,
            8.0,
            &[],
        );
        assert!(pts.len() >= 20, "{} corners", pts.len());
        let out = track(&pa, &pb, &pts, &cfg);
        let mut errs: Vec<f32> = pts
            .iter()
            .zip(&out)
            .filter_map(|(p, q)| {
                q.map(|q| ((q[0] - p[0] - 2.3).powi(2) + (q[1] - p[1] + 1.6).powi(2)).sqrt())
            })
            .collect();
        assert!(errs.len() * 10 >= pts.len() * 9);
        errs.sort_by(f32::total_cmp);
        assert!(
            errs[errs.len() / 2] < 0.15,
            "median error {} px",
            errs[errs.len() / 2]
        );
    }

    fn within(pts: &[[f32; 2]], out: &[Option<[f32; 2]>], shift: [f32; 2], tol: f32) -> usize {
        pts.iter()
            .zip(out)
            .filter(|(p, q)| {
                q.is_some_and(|q| {
                    ((q[0] - p[0] - shift[0]).powi(2) + (q[1] - p[1] - shift[1]).powi(2)).sqrt()
                        < tol
                })
            })
            .count()
    }

    #[test]
    fn a_predicted_track_searches_the_finer_levels_from_its_prediction() {
        let cfg = KltConfig::default();
        assert_eq!(cfg.predicted_levels, 2);
        let a = blobs(0.0, 0.0);
        let pa = Pyramid::new(&a, 3);
        let pts = good_features(
            &pa.levels[0],
            [40.0, 20.0, 120.0, 100.0],
            30,
            0.01,
            8.0,
            &[],
        );
        assert!(pts.len() >= 15, "{} corners", pts.len());
        // A 9.4 px shift, which the whole pyramid finds from zero: from a
        // prediction 0.7 px off, the finer two levels find the same motion.
        let b = blobs(9.4, 3.1);
        let pb = Pyramid::new(&b, 3);
        let full = track(&pa, &pb, &pts, &cfg);
        let guess = vec![[8.8f32, 3.4f32]; pts.len()];
        let predicted = track_from(&pa, &pb, &pts, Some(&guess), &cfg);
        assert!(within(&pts, &full, [9.4, 3.1], 0.2) * 10 >= pts.len() * 9);
        assert!(within(&pts, &predicted, [9.4, 3.1], 0.2) * 10 >= pts.len() * 9);
        for (f, q) in full.iter().zip(&predicted) {
            if let (Some(f), Some(q)) = (f, q) {
                assert!((f[0] - q[0]).abs() < 0.05 && (f[1] - q[1]).abs() < 0.05);
            }
        }
        // A 22.4 px shift is beyond the whole pyramid's reach from zero; a
        // prediction finds it.
        let c = blobs(22.4, 6.1);
        let pc = Pyramid::new(&c, 3);
        let far = track(&pa, &pc, &pts, &cfg);
        assert!(within(&pts, &far, [22.4, 6.1], 0.2) * 2 < pts.len());
        let guess = vec![[21.8f32, 6.4f32]; pts.len()];
        let predicted = track_from(&pa, &pc, &pts, Some(&guess), &cfg);
        assert!(within(&pts, &predicted, [22.4, 6.1], 0.2) * 10 >= pts.len() * 9);
        // No prediction (NaN) is the whole pyramid from zero.
        let none = vec![[f32::NAN, f32::NAN]; pts.len()];
        assert_eq!(track_from(&pa, &pb, &pts, Some(&none), &cfg), full);
        // With `predicted_levels` 0 every level is searched from the
        // prediction.
        let all = KltConfig {
            predicted_levels: 0,
            ..cfg
        };
        let predicted_all = track_from(&pa, &pc, &pts, Some(&guess), &all);
        assert!(within(&pts, &predicted_all, [22.4, 6.1], 0.2) * 10 >= pts.len() * 9);
    }

    #[test]
    fn the_tracker_follows_a_steady_motion_and_keeps_its_features() {
        // Eight frames moving 1.7 px right and 0.9 px down each: every
        // track after the first step has a prediction.
        let cfg = KltConfig {
            max_features: 40,
            ..KltConfig::default()
        };
        let mut t = Tracker::new(cfg);
        for k in 0..8 {
            let img = blobs(1.7 * k as f32, 0.9 * k as f32);
            let s = t.process(k, &img, Some([30.0, 25.0, 120.0, 90.0]));
            if k > 0 {
                assert!(s.lost * 10 <= s.tracked, "frame {k}: {s:?}");
            }
        }
        let mut errs = Vec::new();
        for tr in &t.tracks {
            for w in tr.points.windows(2) {
                let (d0, d1) = (w[1].1[0] - w[0].1[0], w[1].1[1] - w[0].1[1]);
                errs.push(((d0 - 1.7).powi(2) + (d1 - 0.9).powi(2)).sqrt());
            }
        }
        assert!(errs.len() > 100, "{} steps", errs.len());
        errs.sort_by(f32::total_cmp);
        assert!(
            errs[errs.len() * 9 / 10] < 0.15,
            "p90 {} px",
            errs[errs.len() * 9 / 10]
        );
    }
}
