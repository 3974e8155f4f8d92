//! Bundle adjustment and its two small relatives (paper 3.3): the
//! reprojection cost of the paper's equations, minimised by
//! Levenberg-Marquardt with a Huber loss.
//!
//! * [`bundle_adjust`]: cameras and points together; the normal equations
//!   are reduced to the cameras by the Schur complement (points eliminated
//!   block by block), solved densely by Cholesky, and the points recovered
//!   by back-substitution.
//! * [`solve_pose`]: one camera from points of known position (paper
//!   3.3.2 A, "Newton method" on the same cost).
//! * [`triangulate`]: the paper's two-view least-squares motion stereo
//!   (3.3.2 B), the midpoint of the two rays' closest approach.
//!
//! Conventions: a camera is `cam_from_ref` (an [`Iso3`] taking points of the
//! reconstruction's reference frame into the camera's optical frame, +z
//! forward); residuals are in pixels through the camera's [`Intrinsics`].

use nalgebra::{DMatrix, DVector, Matrix2x3, Matrix3, Matrix6, SMatrix, Vector2, Vector3, Vector6};

use crate::math::lm::{minimise, LmDamping, LmProblem, Shrink};
use crate::math::{Intrinsics, Iso3, UnitQuat};

/// One image measurement: `point` seen by `camera` at pixel `uv`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Measurement {
    /// Camera index.
    pub camera: usize,
    /// Point index.
    pub point: usize,
    /// Pixel position (x right, y down; pixel centres at +0.5).
    pub uv: [f64; 2],
}

/// Settings of the Levenberg-Marquardt solvers.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BaConfig {
    /// Most LM iterations (accepted steps). Default 15.
    pub max_iterations: usize,
    /// Huber threshold, px: residuals above it count linearly. Default 2.
    pub huber_px: f64,
    /// Stop when an accepted step lowers the cost by less than this
    /// fraction. Default 1e-5.
    pub tolerance: f64,
    /// First damping factor (times the diagonal). Default 1e-3.
    pub initial_lambda: f64,
}

impl Default for BaConfig {
    fn default() -> Self {
        Self {
            max_iterations: 15,
            huber_px: 2.0,
            tolerance: 1e-5,
            initial_lambda: 1e-3,
        }
    }
}

/// What a solve did.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct BaReport {
    /// Accepted LM steps.
    pub iterations: usize,
    /// RMS reprojection error before, px (over the measurements used).
    pub initial_rms_px: f64,
    /// RMS reprojection error after, px.
    pub final_rms_px: f64,
    /// Measurements used.
    pub measurements: usize,
    /// Free cameras.
    pub cameras: usize,
    /// Free points.
    pub points: usize,
}

/// A soft prior on a camera's centre (reference frame): the camera's
/// position as another sensor gives it (here the robot's own forward
/// kinematics of its encoders).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CentrePrior {
    /// Camera index.
    pub camera: usize,
    /// Expected centre, reference frame (m).
    pub centre: Vector3<f64>,
    /// Expected rotation (`cam_from_ref`), if known.
    pub rotation: Option<UnitQuat>,
}

/// What holds the gauge (and, beyond it, what else is known of the
/// cameras) besides the fixed cameras.
#[derive(Clone, Copy, Debug, Default)]
pub struct Gauge<'a> {
    /// (camera, distance): a stiff prior (1 mm = 10 px) holding that
    /// camera's translation length |t| (its distance from the reference
    /// origin when camera 0 is the reference) at the given distance (m).
    pub scale_anchor: Option<(usize, f64)>,
    /// Camera-centre priors; they fix the scale too.
    pub centres: &'a [CentrePrior],
    /// Weight of the centre priors, px per m of centre error (1 / sigma:
    /// 500 means 2 mm counts as 1 px).
    pub centre_weight: f64,
    /// Weight of the rotation priors, px per rad (1 / sigma).
    pub rotation_weight: f64,
}

impl CentrePrior {
    /// The prior's cost (px^2), and its Gauss-Newton block and gradient
    /// for the left perturbation (rotation q, then translation dt) of
    /// `cam`: the centre -R^T t moves by -R^T dt and not with q; the
    /// rotation error log(R Rp^T) moves by the rotation part.
    fn terms(&self, cam: &Iso3, cw: f64, rw: f64) -> (f64, Matrix6<f64>, Vector6<f64>) {
        let mut h = Matrix6::zeros();
        let mut g = Vector6::zeros();
        let r = cw * (centre(cam) - self.centre);
        let mut cost = r.norm_squared();
        let mut j = SMatrix::<f64, 3, 6>::zeros();
        j.fixed_view_mut::<3, 3>(0, 3)
            .copy_from(&(-cw * cam.rotation.to_rotation_matrix().matrix().transpose()));
        h += j.transpose() * j;
        g -= j.transpose() * r;
        if let Some(q) = self.rotation.filter(|_| rw > 0.0) {
            let e = (cam.rotation * q.inverse()).scaled_axis();
            cost += (rw * e).norm_squared();
            for a in 0..3 {
                h[(a, a)] += rw * rw;
                g[a] -= rw * rw * e[a];
            }
        }
        (cost, h, g)
    }
}

/// Projects a reference-frame point through a camera; None behind it.
pub fn project(k: &Intrinsics, cam_from_ref: &Iso3, x: &Vector3<f64>) -> Option<[f64; 2]> {
    let c = cam_from_ref.rotation * x + cam_from_ref.translation.vector;
    (c.z > 1e-6).then(|| [k.fx * c.x / c.z + k.cx, k.fy * c.y / c.z + k.cy])
}

/// Reprojection error of one measurement, px (infinite behind the camera).
pub fn reprojection_error(
    k: &Intrinsics,
    cam_from_ref: &Iso3,
    x: &Vector3<f64>,
    uv: [f64; 2],
) -> f64 {
    project(k, cam_from_ref, x)
        .map(|p| ((p[0] - uv[0]).powi(2) + (p[1] - uv[1]).powi(2)).sqrt())
        .unwrap_or(f64::INFINITY)
}

/// Residual (predicted - measured, px) and Jacobians with respect to the
/// camera's left perturbation (rotation vector, translation) and the point.
fn linearise(
    k: &Intrinsics,
    cam: &Iso3,
    x: &Vector3<f64>,
    uv: [f64; 2],
) -> Option<(Vector2<f64>, SMatrix<f64, 2, 6>, Matrix2x3<f64>)> {
    let r = cam.rotation.to_rotation_matrix();
    let c = r * x + cam.translation.vector;
    if c.z <= 1e-6 {
        return None;
    }
    let iz = 1.0 / c.z;
    let res = Vector2::new(
        k.fx * c.x * iz + k.cx - uv[0],
        k.fy * c.y * iz + k.cy - uv[1],
    );
    let dp = Matrix2x3::new(
        k.fx * iz,
        0.0,
        -k.fx * c.x * iz * iz,
        0.0,
        k.fy * iz,
        -k.fy * c.y * iz * iz,
    );
    // d c / d omega = -[c]x, d c / d t = I.
    let skew = Matrix3::new(0.0, -c.z, c.y, c.z, 0.0, -c.x, -c.y, c.x, 0.0);
    let mut jc = SMatrix::<f64, 2, 6>::zeros();
    jc.fixed_view_mut::<2, 3>(0, 0).copy_from(&(dp * -skew));
    jc.fixed_view_mut::<2, 3>(0, 3).copy_from(&dp);
    let jp = dp * r.matrix();
    Some((res, jc, jp))
}

/// Huber weight and cost of a residual of norm `e` (px).
fn huber(e: f64, d: f64) -> (f64, f64) {
    if e <= d {
        (1.0, e * e)
    } else {
        (d / e, 2.0 * d * e - d * d)
    }
}

/// Applies a left perturbation (rotation vector, translation).
fn perturb(cam: &Iso3, d: &Vector6<f64>) -> Iso3 {
    let q = UnitQuat::from_scaled_axis(Vector3::new(d[0], d[1], d[2]));
    Iso3::from_parts(
        (q * cam.translation.vector + Vector3::new(d[3], d[4], d[5])).into(),
        q * cam.rotation,
    )
}

/// Robust cost and squared-error sum (for the RMS) over the measurements.
fn total_cost(
    k: &Intrinsics,
    cams: &[Iso3],
    pts: &[Vector3<f64>],
    ms: &[&Measurement],
    d: f64,
) -> (f64, f64) {
    let mut cost = 0.0;
    let mut sq = 0.0;
    for m in ms {
        let e = reprojection_error(k, &cams[m.camera], &pts[m.point], m.uv);
        let e = if e.is_finite() { e } else { 1e3 };
        cost += huber(e, d).1;
        sq += e * e;
    }
    (cost, sq)
}

/// The damping schedule of the reprojection solvers.
const BA_DAMPING: LmDamping = LmDamping {
    initial: 0.0,
    shrink: Shrink::DivideBy(3.0),
    grow_on_worse: 4.0,
    grow_on_singular: 10.0,
    tries: 10,
    floor: 1e-9,
};

/// Weight of the scale anchor, px per m of |t| error (1 mm = 10 px).
const ANCHOR_W: f64 = 1e4;

/// Adds `lambda` times the diagonal (at least 1e-9) plus 1e-12 to `a`'s
/// diagonal: the LM damping of one block.
fn damp<const N: usize>(a: &mut SMatrix<f64, N, N>, lambda: f64) {
    for j in 0..N {
        a[(j, j)] += lambda * a[(j, j)].max(1e-9) + 1e-12;
    }
}

/// Bundle adjustment as an [`LmProblem`]: the free unknowns' indices, the
/// gauge terms, the last linearisation and the candidate.
struct BaProblem<'a> {
    k: &'a Intrinsics,
    cameras: &'a mut [Iso3],
    points: &'a mut [Vector3<f64>],
    ms: Vec<&'a Measurement>,
    /// Free-camera index per camera (`usize::MAX`: fixed).
    cam_index: Vec<usize>,
    /// Free-point index per point (`usize::MAX`: fixed).
    pt_index: Vec<usize>,
    /// Measurements (indices into `ms`) per free point.
    by_point: Vec<Vec<usize>>,
    huber_px: f64,
    anchor: Option<(usize, f64)>,
    priors: Vec<CentrePrior>,
    centre_weight: f64,
    rotation_weight: f64,
    // The last linearisation: camera blocks and gradients, point blocks
    // and gradients, and each measurement's camera-point block.
    u: Vec<Matrix6<f64>>,
    bc: Vec<Vector6<f64>>,
    v: Vec<Matrix3<f64>>,
    bp: Vec<Vector3<f64>>,
    w: Vec<SMatrix<f64, 6, 3>>,
    // Scratch of the reduced camera system.
    blocks: Vec<Matrix6<f64>>,
    ys: Vec<(usize, SMatrix<f64, 6, 3>, SMatrix<f64, 6, 3>)>,
    // The candidate and its squared-error sum; the current one's.
    new_cams: Vec<Iso3>,
    new_pts: Vec<Vector3<f64>>,
    new_sq: f64,
    sq: f64,
}

impl BaProblem<'_> {
    /// Cost of the gauge terms (scale anchor and centre priors), px^2.
    fn gauge_cost(&self, cams: &[Iso3]) -> f64 {
        let (cw, rw) = (self.centre_weight, self.rotation_weight);
        self.anchor
            .map(|(c, dist)| (ANCHOR_W * (cams[c].translation.vector.norm() - dist)).powi(2))
            .unwrap_or(0.0)
            + self
                .priors
                .iter()
                .map(|p| p.terms(&cams[p.camera], cw, rw).0)
                .sum::<f64>()
    }

    /// Robust cost (with the gauge terms) and squared-error sum of `cams`
    /// and `pts`.
    fn cost_of(&self, cams: &[Iso3], pts: &[Vector3<f64>]) -> (f64, f64) {
        let (c, sq) = total_cost(self.k, cams, pts, &self.ms, self.huber_px);
        (c + self.gauge_cost(cams), sq)
    }

    /// The gauge terms' Gauss-Newton blocks, added to the camera blocks.
    fn linearise_gauge(&mut self) {
        if let Some((c, dist)) = self.anchor {
            let t = self.cameras[c].translation.vector;
            let n = t.norm().max(1e-12);
            let mut j = Vector6::<f64>::zeros();
            j.fixed_rows_mut::<3>(3).copy_from(&(t / n * ANCHOR_W));
            let r = ANCHOR_W * (n - dist);
            let ci = self.cam_index[c];
            self.u[ci] += j * j.transpose();
            self.bc[ci] -= j * r;
        }
        for p in &self.priors {
            let (_, h, g) = p.terms(
                &self.cameras[p.camera],
                self.centre_weight,
                self.rotation_weight,
            );
            let ci = self.cam_index[p.camera];
            self.u[ci] += h;
            self.bc[ci] += g;
        }
    }

    /// The damped reduced camera system (Schur complement of the points)
    /// and its right-hand side; `vinv` are the damped point blocks' inverses.
    fn reduced_system(
        &mut self,
        lambda: f64,
        vinv: &[Matrix3<f64>],
    ) -> (DMatrix<f64>, DVector<f64>) {
        let nc = self.u.len();
        let nr = 6 * nc;
        // Assembled as 6 x 6 blocks (upper triangle, row-major by camera)
        // and copied into one matrix.
        self.blocks.clear();
        self.blocks.resize(nc * nc, Matrix6::zeros());
        let mut rhs = DVector::<f64>::zeros(nr);
        for (ci, (uc, b)) in self.u.iter().zip(&self.bc).enumerate() {
            let mut a = *uc;
            damp(&mut a, lambda);
            self.blocks[ci * nc + ci] += a;
            let mut v = rhs.fixed_rows_mut::<6>(6 * ci);
            v += b;
        }
        for (pi, list) in self.by_point.iter().enumerate() {
            self.ys.clear();
            let (cam_index, ms, w) = (&self.cam_index, &self.ms, &self.w);
            self.ys.extend(list.iter().filter_map(|&i| {
                let ci = cam_index[ms[i].camera];
                (ci != usize::MAX).then(|| (ci, w[i] * vinv[pi], w[i]))
            }));
            for (a, (ca, ya, _)) in self.ys.iter().enumerate() {
                let sub = ya * self.bp[pi];
                let mut v = rhs.fixed_rows_mut::<6>(6 * ca);
                v -= sub;
                for (cb, _, wb) in &self.ys[a..] {
                    if ca <= cb {
                        sub_outer(&mut self.blocks[ca * nc + cb], ya, wb);
                    } else {
                        sub_outer(&mut self.blocks[cb * nc + ca], wb, ya);
                    }
                }
            }
        }
        let mut s = DMatrix::<f64>::zeros(nr, nr);
        for ca in 0..nc {
            for cb in ca..nc {
                let b = &self.blocks[ca * nc + cb];
                for c in 0..6 {
                    for r in 0..6 {
                        s[(6 * ca + r, 6 * cb + c)] = b[(r, c)];
                        s[(6 * cb + c, 6 * ca + r)] = b[(r, c)];
                    }
                }
            }
        }
        (s, rhs)
    }
}

impl LmProblem for BaProblem<'_> {
    fn linearise(&mut self, _cost: f64) -> bool {
        let (nc, np) = (self.u.len(), self.v.len());
        self.u = vec![Matrix6::zeros(); nc];
        self.bc = vec![Vector6::zeros(); nc];
        self.v = vec![Matrix3::zeros(); np];
        self.bp = vec![Vector3::zeros(); np];
        self.w = vec![SMatrix::zeros(); self.ms.len()];
        for (i, m) in self.ms.iter().enumerate() {
            let Some((r, jc, jp)) =
                linearise(self.k, &self.cameras[m.camera], &self.points[m.point], m.uv)
            else {
                continue;
            };
            let (wt, _) = huber(r.norm(), self.huber_px);
            let (ci, pi) = (self.cam_index[m.camera], self.pt_index[m.point]);
            if ci != usize::MAX {
                self.u[ci] += wt * jc.transpose() * jc;
                self.bc[ci] -= wt * jc.transpose() * r;
            }
            if pi != usize::MAX {
                self.v[pi] += wt * jp.transpose() * jp;
                self.bp[pi] -= wt * jp.transpose() * r;
            }
            if ci != usize::MAX && pi != usize::MAX {
                self.w[i] = wt * jc.transpose() * jp;
            }
        }
        self.linearise_gauge();
        true
    }

    fn candidate(&mut self, lambda: f64) -> Option<f64> {
        let vinv: Vec<Matrix3<f64>> = self
            .v
            .iter()
            .map(|vp| {
                let mut a = *vp;
                damp(&mut a, lambda);
                a.try_inverse().unwrap_or_else(Matrix3::zeros)
            })
            .collect();
        let (s, rhs) = self.reduced_system(lambda, &vinv);
        let dc = if s.nrows() > 0 {
            s.cholesky()?.solve(&rhs)
        } else {
            DVector::zeros(0)
        };
        self.new_cams.copy_from_slice(self.cameras);
        for (i, c) in self.new_cams.iter_mut().enumerate() {
            let ci = self.cam_index[i];
            if ci != usize::MAX {
                *c = perturb(c, &dc.fixed_rows::<6>(6 * ci).into_owned());
            }
        }
        // Back-substitution for the points.
        self.new_pts.copy_from_slice(self.points);
        for (i, p) in self.new_pts.iter_mut().enumerate() {
            let pi = self.pt_index[i];
            if pi == usize::MAX {
                continue;
            }
            let mut b = self.bp[pi];
            for &mi in &self.by_point[pi] {
                let ci = self.cam_index[self.ms[mi].camera];
                if ci != usize::MAX {
                    b -= self.w[mi].transpose() * dc.fixed_rows::<6>(6 * ci);
                }
            }
            *p += vinv[pi] * b;
        }
        let (c2, sq2) = self.cost_of(&self.new_cams, &self.new_pts);
        self.new_sq = sq2;
        Some(c2)
    }

    fn accept(&mut self) {
        self.cameras.copy_from_slice(&self.new_cams);
        self.points.copy_from_slice(&self.new_pts);
        self.sq = self.new_sq;
    }
}

/// Index of each of `n` unknowns among the free ones (those `fixed` marks
/// false), and their count; `usize::MAX` for fixed ones and for those
/// beyond `fixed`'s length.
fn free_indices(n: usize, fixed: &[bool]) -> (Vec<usize>, usize) {
    let mut index = vec![usize::MAX; n];
    let mut free = 0;
    for (i, f) in fixed.iter().enumerate() {
        if !f {
            index[i] = free;
            free += 1;
        }
    }
    (index, free)
}

/// Adjusts the cameras and points not marked fixed so as to minimise the
/// robust reprojection cost over `measurements`. Cameras and points are
/// changed in place; measurements touching only fixed unknowns are ignored.
/// Fix at least one camera (the pose gauge); the scale gauge is fixed by
/// `gauge` (a scale anchor, or camera-centre priors, which are squared
/// into the cost as `(weight * |centre - prior|)^2`, px^2).
#[allow(clippy::too_many_arguments)]
pub fn bundle_adjust(
    k: &Intrinsics,
    cameras: &mut [Iso3],
    points: &mut [Vector3<f64>],
    measurements: &[Measurement],
    camera_fixed: &[bool],
    point_fixed: &[bool],
    gauge: &Gauge,
    cfg: &BaConfig,
) -> BaReport {
    let (cam_index, nc) = free_indices(cameras.len(), camera_fixed);
    let (pt_index, np) = free_indices(points.len(), point_fixed);
    let ms: Vec<&Measurement> = measurements
        .iter()
        .filter(|m| cam_index[m.camera] != usize::MAX || pt_index[m.point] != usize::MAX)
        .collect();
    let mut report = BaReport {
        measurements: ms.len(),
        cameras: nc,
        points: np,
        ..Default::default()
    };
    if ms.is_empty() {
        return report;
    }
    let free_camera = |c: usize| c < cameras.len() && cam_index[c] != usize::MAX;
    let anchor = gauge.scale_anchor.filter(|a| free_camera(a.0));
    let priors: Vec<CentrePrior> = gauge
        .centres
        .iter()
        .filter(|p| free_camera(p.camera))
        .copied()
        .collect();
    // Measurements grouped by free point, for the Schur complement.
    let mut by_point: Vec<Vec<usize>> = vec![Vec::new(); np];
    for (i, m) in ms.iter().enumerate() {
        if pt_index[m.point] != usize::MAX {
            by_point[pt_index[m.point]].push(i);
        }
    }
    let (new_cams, new_pts) = (cameras.to_vec(), points.to_vec());
    let mut problem = BaProblem {
        k,
        cameras,
        points,
        ms,
        cam_index,
        pt_index,
        by_point,
        huber_px: cfg.huber_px,
        anchor,
        priors,
        centre_weight: gauge.centre_weight,
        rotation_weight: gauge.rotation_weight,
        u: vec![Matrix6::zeros(); nc],
        bc: Vec::new(),
        v: vec![Matrix3::zeros(); np],
        bp: Vec::new(),
        w: Vec::new(),
        blocks: Vec::new(),
        ys: Vec::new(),
        new_cams,
        new_pts,
        new_sq: 0.0,
        sq: 0.0,
    };
    let (cost, sq) = problem.cost_of(problem.cameras, problem.points);
    problem.sq = sq;
    let n = problem.ms.len() as f64;
    report.initial_rms_px = (sq / n).sqrt();
    let damping = LmDamping {
        initial: cfg.initial_lambda,
        ..BA_DAMPING
    };
    let out = minimise(
        &mut problem,
        cost,
        cfg.max_iterations,
        cfg.tolerance,
        &damping,
    );
    report.iterations = out.iterations;
    report.final_rms_px = (problem.sq / n).sqrt();
    report
}

/// `dst -= a b^T` for 6 x 3 blocks, written out over the column-major
/// storage (the generic product is not inlined and dominated the Schur
/// complement). Same products and sums in the same order as
/// `dst -= a * b.transpose()`.
#[inline]
fn sub_outer(dst: &mut Matrix6<f64>, a: &SMatrix<f64, 6, 3>, b: &SMatrix<f64, 6, 3>) {
    let (a, b) = (a.as_slice(), b.as_slice());
    let d = dst.as_mut_slice();
    for c in 0..6 {
        let (b0, b1, b2) = (b[c], b[6 + c], b[12 + c]);
        for r in 0..6 {
            d[6 * c + r] -= a[r] * b0 + a[6 + r] * b1 + a[12 + r] * b2;
        }
    }
}

/// The single-camera pose solve as an [`LmProblem`].
struct PoseProblem<'a, F> {
    k: &'a Intrinsics,
    points: &'a [Vector3<f64>],
    uvs: &'a [[f64; 2]],
    huber_px: f64,
    prior: Option<(CentrePrior, f64, f64)>,
    cam: Iso3,
    next: Iso3,
    h: Matrix6<f64>,
    g: Vector6<f64>,
    cost_of: F,
}

impl<F: Fn(&Iso3) -> f64> LmProblem for PoseProblem<'_, F> {
    fn linearise(&mut self, _cost: f64) -> bool {
        self.h = Matrix6::zeros();
        self.g = Vector6::zeros();
        for (x, uv) in self.points.iter().zip(self.uvs) {
            if let Some((r, jc, _)) = linearise(self.k, &self.cam, x, *uv) {
                let (wt, _) = huber(r.norm(), self.huber_px);
                self.h += wt * jc.transpose() * jc;
                self.g -= wt * jc.transpose() * r;
            }
        }
        if let Some((p, cw, rw)) = self.prior {
            let (_, hp, gp) = p.terms(&self.cam, cw, rw);
            self.h += hp;
            self.g += gp;
        }
        true
    }

    fn candidate(&mut self, lambda: f64) -> Option<f64> {
        let mut a = self.h;
        damp(&mut a, lambda);
        let step = a.cholesky()?.solve(&self.g);
        self.next = perturb(&self.cam, &step);
        Some((self.cost_of)(&self.next))
    }

    fn accept(&mut self) {
        self.cam = self.next;
    }
}

/// Estimates one camera (`cam_from_ref`) from points of known position and
/// their pixels, starting from `init`. Returns the pose and each
/// measurement's final reprojection error, px.
pub fn solve_pose(
    k: &Intrinsics,
    points: &[Vector3<f64>],
    uvs: &[[f64; 2]],
    init: Iso3,
    cfg: &BaConfig,
) -> (Iso3, Vec<f64>) {
    solve_pose_with_prior(k, points, uvs, init, None, cfg)
}

/// [`solve_pose`] with a pose prior (the prior's `camera` is ignored) and
/// its weights (px per m of centre error, px per rad of rotation error).
pub fn solve_pose_with_prior(
    k: &Intrinsics,
    points: &[Vector3<f64>],
    uvs: &[[f64; 2]],
    init: Iso3,
    prior: Option<(CentrePrior, f64, f64)>,
    cfg: &BaConfig,
) -> (Iso3, Vec<f64>) {
    let d = cfg.huber_px;
    let cost_of = |cam: &Iso3| {
        points
            .iter()
            .zip(uvs)
            .map(|(x, uv)| {
                let e = reprojection_error(k, cam, x, *uv);
                huber(if e.is_finite() { e } else { 1e3 }, d).1
            })
            .sum::<f64>()
            + prior
                .map(|(p, cw, rw)| p.terms(cam, cw, rw).0)
                .unwrap_or(0.0)
    };
    let mut problem = PoseProblem {
        k,
        points,
        uvs,
        huber_px: d,
        prior,
        cam: init,
        next: init,
        h: Matrix6::zeros(),
        g: Vector6::zeros(),
        cost_of,
    };
    let cost = (problem.cost_of)(&init);
    let damping = LmDamping {
        initial: cfg.initial_lambda,
        ..BA_DAMPING
    };
    minimise(
        &mut problem,
        cost,
        cfg.max_iterations.max(1) * 2,
        cfg.tolerance,
        &damping,
    );
    let cam = problem.cam;
    let errs = points
        .iter()
        .zip(uvs)
        .map(|(x, uv)| reprojection_error(k, &cam, x, *uv))
        .collect();
    (cam, errs)
}

/// The camera centre of `cam_from_ref`, reference frame.
pub fn centre(cam_from_ref: &Iso3) -> Vector3<f64> {
    -(cam_from_ref.rotation.inverse() * cam_from_ref.translation.vector)
}

/// Two-view least-squares triangulation (the paper's motion stereo):
/// minimises |X - (c_a + s_a d_a)|^2 + |X - (c_b + s_b d_b)|^2 over the two
/// ray parameters, i.e. the midpoint of the rays' closest approach. Rays
/// come from pixels `uv_a`, `uv_b` in cameras `a`, `b` (`cam_from_ref`).
/// Returns the point and the angle between the rays (rad); None when the
/// rays are parallel or the point lies behind either camera.
pub fn triangulate(
    k: &Intrinsics,
    a: &Iso3,
    uv_a: [f64; 2],
    b: &Iso3,
    uv_b: [f64; 2],
) -> Option<(Vector3<f64>, f64)> {
    let ray = |cam: &Iso3, uv: [f64; 2]| {
        let m = Vector3::new((uv[0] - k.cx) / k.fx, (uv[1] - k.cy) / k.fy, 1.0);
        (cam.rotation.inverse() * m).normalize()
    };
    let (ca, cb) = (centre(a), centre(b));
    let (da, db) = (ray(a, uv_a), ray(b, uv_b));
    let cosang = da.dot(&db);
    let den = 1.0 - cosang * cosang;
    if den < 1e-10 {
        return None;
    }
    let w0 = ca - cb;
    let (p, q) = (da.dot(&w0), db.dot(&w0));
    let sa = (cosang * q - p) / den;
    let sb = (q - cosang * p) / den;
    if sa <= 0.0 || sb <= 0.0 {
        return None;
    }
    let x = 0.5 * ((ca + sa * da) + (cb + sb * db));
    Some((x, cosang.clamp(-1.0, 1.0).acos()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn k() -> Intrinsics {
        Intrinsics::from_hfov(640, 480, 60f64.to_radians())
    }

    /// Cameras on an arc 0.25 m from a cloud of points, looking at it.
    fn scene(seed: u64, ncam: usize, npts: usize) -> (Vec<Iso3>, Vec<Vector3<f64>>) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let pts = (0..npts)
            .map(|_| {
                Vector3::new(
                    rng.random_range(-0.05..0.05),
                    rng.random_range(-0.05..0.05),
                    rng.random_range(-0.05..0.05),
                )
            })
            .collect();
        let cams = (0..ncam)
            .map(|i| {
                let a = -0.4 + 0.8 * i as f64 / (ncam - 1) as f64;
                let eye = nalgebra::Point3::new(0.25 * a.sin(), 0.05 * a, -0.25 * a.cos());
                let world_from_cam = Iso3::face_towards(
                    &eye,
                    &nalgebra::Point3::origin(),
                    &Vector3::new(0.0, -1.0, 0.0),
                );
                world_from_cam.inverse()
            })
            .collect();
        (cams, pts)
    }

    fn measure(cams: &[Iso3], pts: &[Vector3<f64>], noise: f64, seed: u64) -> Vec<Measurement> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let nd = rand_distr::Normal::new(0.0, noise.max(1e-300)).unwrap();
        let mut ms = Vec::new();
        for (c, cam) in cams.iter().enumerate() {
            for (p, x) in pts.iter().enumerate() {
                let uv = project(&k(), cam, x).unwrap();
                let e = |r: &mut ChaCha8Rng| {
                    if noise > 0.0 {
                        rand_distr::Distribution::sample(&nd, r)
                    } else {
                        0.0
                    }
                };
                ms.push(Measurement {
                    camera: c,
                    point: p,
                    uv: [uv[0] + e(&mut rng), uv[1] + e(&mut rng)],
                });
            }
        }
        ms
    }

    #[test]
    fn bundle_adjustment_reaches_the_noise_floor() {
        let (cams, pts) = scene(1, 12, 80);
        let noise = 0.5;
        let ms = measure(&cams, &pts, noise, 2);
        // Perturb everything but the first two cameras (gauge: pose and
        // scale), by 5 mm / 1 deg and 5 mm per point.
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut c2 = cams.clone();
        for c in c2.iter_mut().skip(2) {
            let d = Vector6::from_fn(|i, _| {
                if i < 3 {
                    rng.random_range(-0.017..0.017)
                } else {
                    rng.random_range(-0.005..0.005)
                }
            });
            *c = perturb(c, &d);
        }
        let mut p2: Vec<Vector3<f64>> = pts
            .iter()
            .map(|p| p + Vector3::from_fn(|_, _| rng.random_range(-0.005..0.005)))
            .collect();
        let mut fixed = vec![false; cams.len()];
        fixed[0] = true;
        fixed[1] = true;
        let r = bundle_adjust(
            &k(),
            &mut c2,
            &mut p2,
            &ms,
            &fixed,
            &vec![false; pts.len()],
            &Gauge::default(),
            &BaConfig {
                max_iterations: 30,
                ..Default::default()
            },
        );
        // Noise floor: sigma * sqrt((2N - unknowns) / 2N) per axis, times
        // sqrt(2) for the norm.
        let n = 2.0 * ms.len() as f64;
        let dof = 6.0 * 10.0 + 3.0 * 80.0;
        let floor = noise * (2.0 * (n - dof) / n).sqrt();
        assert!(r.initial_rms_px > 10.0 * floor, "{r:?}");
        assert!(
            (r.final_rms_px - floor).abs() < 0.05 * floor,
            "final {} px vs floor {floor} px ({r:?})",
            r.final_rms_px
        );
        let worst = c2
            .iter()
            .zip(&cams)
            .map(|(a, b)| (centre(a) - centre(b)).norm())
            .fold(0.0, f64::max);
        // 0.5 px noise over 80 points: the centres land within about a
        // millimetre of the truth (measured 1.1 mm worst of 10).
        assert!(worst < 2e-3, "camera centre error {worst} m");
    }

    #[test]
    fn pose_solver_recovers_a_known_pose() {
        let (cams, pts) = scene(4, 5, 40);
        let ms = measure(&cams[2..3], &pts, 0.3, 5);
        let uvs: Vec<[f64; 2]> = ms.iter().map(|m| m.uv).collect();
        let init = perturb(
            &cams[2],
            &Vector6::new(0.05, -0.04, 0.03, 0.02, -0.01, 0.015),
        );
        let (est, errs) = solve_pose(&k(), &pts, &uvs, init, &BaConfig::default());
        let dc = (centre(&est) - centre(&cams[2])).norm();
        let da = est.rotation.angle_to(&cams[2].rotation);
        assert!(dc < 1e-3 && da < 2e-3, "{dc} m, {da} rad");
        let rms = (errs.iter().map(|e| e * e).sum::<f64>() / errs.len() as f64).sqrt();
        assert!(rms < 0.6, "{rms} px");
    }

    #[test]
    fn triangulation_recovers_a_known_point() {
        let (cams, _) = scene(6, 5, 1);
        let x = Vector3::new(0.012, -0.03, 0.021);
        let (ua, ub) = (
            project(&k(), &cams[0], &x).unwrap(),
            project(&k(), &cams[4], &x).unwrap(),
        );
        let (est, ang) = triangulate(&k(), &cams[0], ua, &cams[4], ub).unwrap();
        assert!((est - x).norm() < 1e-9, "{}", (est - x).norm());
        assert!(ang > 0.5, "{ang} rad between the rays");
        // Parallel rays (same camera) are refused.
        assert!(triangulate(&k(), &cams[0], ua, &cams[0], ua).is_none());
    }

    #[test]
    fn centre_priors_hold_the_scale_and_rotation_priors_the_rotation() {
        // The cameras' true centres (and rotations) as priors; the start is
        // the true scene 30 % too big with one camera fixed and no anchor:
        // only the priors say how big it is.
        let (cams, pts) = scene(5, 8, 60);
        let ms = measure(&cams, &pts, 0.3, 6);
        let s0 = 1.3;
        let mut c2: Vec<Iso3> = cams
            .iter()
            .map(|c| Iso3::from_parts((c.translation.vector * s0).into(), c.rotation))
            .collect();
        let mut p2: Vec<Vector3<f64>> = pts.iter().map(|p| p * s0).collect();
        // Pin camera 0 at its true pose (the reference).
        c2[0] = cams[0];
        let priors: Vec<CentrePrior> = cams
            .iter()
            .enumerate()
            .map(|(i, c)| CentrePrior {
                camera: i,
                centre: centre(c),
                rotation: Some(c.rotation),
            })
            .collect();
        let mut fixed = vec![false; cams.len()];
        fixed[0] = true;
        let r = bundle_adjust(
            &k(),
            &mut c2,
            &mut p2,
            &ms,
            &fixed,
            &vec![false; pts.len()],
            &Gauge {
                scale_anchor: None,
                centres: &priors,
                centre_weight: 1000.0,
                rotation_weight: 1.0 / 0.5f64.to_radians(),
            },
            &BaConfig {
                max_iterations: 50,
                ..Default::default()
            },
        );
        assert!(r.final_rms_px < 0.5, "{r:?}");
        for (a, b) in c2.iter().zip(&cams) {
            assert!((centre(a) - centre(b)).norm() < 1e-3, "{a} vs {b}");
            assert!(a.rotation.angle_to(&b.rotation) < 0.2f64.to_radians());
        }
        let worst = p2
            .iter()
            .zip(&pts)
            .map(|(a, b)| (a - b).norm())
            .fold(0.0, f64::max);
        assert!(worst < 2e-3, "worst point {worst} m");
        // A pose solve with the prior alone (no points) lands on the prior.
        let (pose, _) = solve_pose_with_prior(
            &k(),
            &[],
            &[],
            Iso3::identity(),
            Some((priors[3], 1000.0, 100.0)),
            &BaConfig::default(),
        );
        assert!((centre(&pose) - centre(&cams[3])).norm() < 1e-4);
        assert!(pose.rotation.angle_to(&cams[3].rotation) < 1e-3);
    }
}
