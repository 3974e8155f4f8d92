//! Tomasi-Kanade factorisation under weak perspective (paper 3.3, the
//! initial reconstruction from the first frames): the registered
//! measurement matrix W (2F x P, normalised image coordinates with each
//! row's mean removed) is cut to rank 3 by SVD, W = M S, and the affine
//! ambiguity is removed by the metric constraints of a scaled orthographic
//! camera (the two rows of each frame's motion are orthogonal and of equal
//! length). Shape and motion come out up to one global scale and a
//! rotation (and the usual depth-reversal ambiguity); bundle adjustment
//! and the laser's range fix the rest later.

use nalgebra::{DMatrix, DVector, Matrix3, Vector3};

/// The factorisation's result.
#[derive(Clone, Debug)]
pub struct Factorization {
    /// Per frame, the two motion rows (x and y image axes in the object
    /// frame, times the frame's weak-perspective scale).
    pub motion: Vec<[Vector3<f64>; 2]>,
    /// Per frame, the image-plane translation (the rows' means).
    pub translation: Vec<[f64; 2]>,
    /// The shape, one column per point, centred on the points' centroid.
    pub shape: Vec<Vector3<f64>>,
    /// Singular values of the centred W (all, descending).
    pub singular_values: Vec<f64>,
    /// RMS residual of W - M S, in the units of W.
    pub residual_rms: f64,
}

/// Why the factorisation failed.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum FactorizeError {
    /// Not enough data.
    #[error("factorisation needs at least 3 frames and 4 points, got {frames} frames and {points} points")]
    TooFew {
        /// Frames given.
        frames: usize,
        /// Points given.
        points: usize,
    },
    /// The metric upgrade found no positive-definite solution.
    #[error("metric upgrade failed: {0}")]
    Metric(String),
}

/// Factorises `obs[f][p]` = normalised image coordinates (x, y) of point p
/// in frame f (every point seen in every frame).
pub fn factorize(obs: &[Vec<[f64; 2]>]) -> Result<Factorization, FactorizeError> {
    let f = obs.len();
    let p = obs.first().map(|o| o.len()).unwrap_or(0);
    if f < 3 || p < 4 || obs.iter().any(|o| o.len() != p) {
        return Err(FactorizeError::TooFew {
            frames: f,
            points: p,
        });
    }
    let mut w = DMatrix::<f64>::zeros(2 * f, p);
    let mut translation = Vec::with_capacity(f);
    for (i, o) in obs.iter().enumerate() {
        let mx = o.iter().map(|q| q[0]).sum::<f64>() / p as f64;
        let my = o.iter().map(|q| q[1]).sum::<f64>() / p as f64;
        translation.push([mx, my]);
        for (j, q) in o.iter().enumerate() {
            w[(2 * i, j)] = q[0] - mx;
            w[(2 * i + 1, j)] = q[1] - my;
        }
    }
    let svd = w.clone().svd(true, true);
    let (Some(u), Some(vt)) = (svd.u, svd.v_t) else {
        return Err(FactorizeError::Metric("SVD did not converge".into()));
    };
    let mut order: Vec<usize> = (0..svd.singular_values.len()).collect();
    order.sort_by(|a, b| svd.singular_values[*b].total_cmp(&svd.singular_values[*a]));
    let s: Vec<f64> = order.iter().map(|&k| svd.singular_values[k]).collect();
    let mut mh = DMatrix::<f64>::zeros(2 * f, 3);
    let mut sh = DMatrix::<f64>::zeros(3, p);
    for (c, &k) in order.iter().take(3).enumerate() {
        let r = svd.singular_values[k].sqrt();
        for i in 0..2 * f {
            mh[(i, c)] = u[(i, k)] * r;
        }
        for j in 0..p {
            sh[(c, j)] = vt[(k, j)] * r;
        }
    }
    // Metric upgrade: L = Q Q^T symmetric, 6 unknowns
    // (l11, l12, l13, l22, l23, l33); per frame a^T L a - b^T L b = 0 and
    // a^T L b = 0; plus a_1^T L a_1 = 1 for the scale.
    let coef = |a: &Vector3<f64>, b: &Vector3<f64>| {
        [
            a[0] * b[0],
            a[0] * b[1] + a[1] * b[0],
            a[0] * b[2] + a[2] * b[0],
            a[1] * b[1],
            a[1] * b[2] + a[2] * b[1],
            a[2] * b[2],
        ]
    };
    let rows = 2 * f + 1;
    let mut a = DMatrix::<f64>::zeros(rows, 6);
    let mut rhs = DVector::<f64>::zeros(rows);
    for i in 0..f {
        let mi = Vector3::new(mh[(2 * i, 0)], mh[(2 * i, 1)], mh[(2 * i, 2)]);
        let mj = Vector3::new(mh[(2 * i + 1, 0)], mh[(2 * i + 1, 1)], mh[(2 * i + 1, 2)]);
        let (ii, jj, ij) = (coef(&mi, &mi), coef(&mj, &mj), coef(&mi, &mj));
        for k in 0..6 {
            a[(2 * i, k)] = ii[k] - jj[k];
            a[(2 * i + 1, k)] = ij[k];
        }
        if i == 0 {
            for k in 0..6 {
                a[(2 * f, k)] = ii[k];
            }
            rhs[2 * f] = 1.0;
        }
    }
    let sol = a
        .svd(true, true)
        .solve(&rhs, 1e-12)
        .map_err(|e| FactorizeError::Metric(e.to_string()))?;
    let l = Matrix3::new(
        sol[0], sol[1], sol[2], sol[1], sol[3], sol[4], sol[2], sol[4], sol[5],
    );
    let eig = l.symmetric_eigen();
    if eig.eigenvalues.iter().any(|v| *v <= 0.0) {
        return Err(FactorizeError::Metric(format!(
            "Q Q^T is not positive definite (eigenvalues {:?}): the motion is too small or the points are degenerate",
            eig.eigenvalues.as_slice()
        )));
    }
    let q = eig.eigenvectors * Matrix3::from_diagonal(&eig.eigenvalues.map(f64::sqrt));
    let q_inv = q
        .try_inverse()
        .ok_or_else(|| FactorizeError::Metric("Q is singular".into()))?;
    let q_d = DMatrix::from_column_slice(3, 3, q.as_slice());
    let qi_d = DMatrix::from_column_slice(3, 3, q_inv.as_slice());
    let m = &mh * &q_d;
    let sh2 = &qi_d * &sh;
    let motion = (0..f)
        .map(|i| {
            [
                Vector3::new(m[(2 * i, 0)], m[(2 * i, 1)], m[(2 * i, 2)]),
                Vector3::new(m[(2 * i + 1, 0)], m[(2 * i + 1, 1)], m[(2 * i + 1, 2)]),
            ]
        })
        .collect();
    let shape = (0..p)
        .map(|j| Vector3::new(sh2[(0, j)], sh2[(1, j)], sh2[(2, j)]))
        .collect();
    let resid = &w - &m * &sh2;
    let residual_rms = (resid.norm_squared() / (2 * f * p) as f64).sqrt();
    Ok(Factorization {
        motion,
        translation,
        shape,
        singular_values: s,
        residual_rms,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// Best similarity (allowing a reflection) aligning `a` to `b`; RMS error.
    fn aligned_rms(a: &[Vector3<f64>], b: &[Vector3<f64>]) -> f64 {
        let n = a.len() as f64;
        let ca = a.iter().sum::<Vector3<f64>>() / n;
        let cb = b.iter().sum::<Vector3<f64>>() / n;
        let mut h = Matrix3::zeros();
        let mut sa = 0.0;
        for (x, y) in a.iter().zip(b) {
            h += (x - ca) * (y - cb).transpose();
            sa += (x - ca).norm_squared();
        }
        let svd = h.svd(true, true);
        let (u, vt) = (svd.u.unwrap(), svd.v_t.unwrap());
        let r = vt.transpose() * u.transpose();
        let scale = svd.singular_values.sum() / sa;
        (a.iter()
            .zip(b)
            .map(|(x, y)| ((r * (x - ca)) * scale - (y - cb)).norm_squared())
            .sum::<f64>()
            / n)
            .sqrt()
    }

    fn synthetic(noise: f64, seed: u64) -> (Vec<Vector3<f64>>, Vec<Vec<[f64; 2]>>) {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let pts: Vec<Vector3<f64>> = (0..60)
            .map(|_| {
                Vector3::new(
                    rng.random_range(-0.04..0.04),
                    rng.random_range(-0.03..0.03),
                    rng.random_range(-0.03..0.03),
                )
            })
            .collect();
        let nd = rand_distr::Normal::new(0.0, noise.max(1e-300)).unwrap();
        let obs = (0..10)
            .map(|k| {
                let r = nalgebra::Rotation3::from_euler_angles(
                    0.05 * k as f64,
                    0.08 * k as f64 - 0.3,
                    0.03 * k as f64,
                );
                let s = 1.0 / (0.25 + 0.005 * k as f64);
                pts.iter()
                    .map(|x| {
                        let c = r * x;
                        let e = |rng: &mut rand_chacha::ChaCha8Rng| {
                            if noise > 0.0 {
                                rand_distr::Distribution::sample(&nd, rng)
                            } else {
                                0.0
                            }
                        };
                        [
                            s * c.x + 0.01 * k as f64 + e(&mut rng),
                            s * c.y - 0.02 + e(&mut rng),
                        ]
                    })
                    .collect()
            })
            .collect();
        (pts, obs)
    }

    #[test]
    fn recovers_shape_and_motion_under_weak_perspective() {
        let (pts, obs) = synthetic(0.0, 3);
        let f = factorize(&obs).unwrap();
        let rms = aligned_rms(&f.shape, &pts);
        assert!(rms < 1e-9, "shape error {rms} m");
        assert!(f.residual_rms < 1e-12);
        assert!(f.singular_values[3] < 1e-9 * f.singular_values[0], "rank 3");
        for m in &f.motion {
            // Rows orthogonal and of equal length (one scale per frame).
            assert!(m[0].dot(&m[1]).abs() < 1e-9 * m[0].norm_squared());
            assert!((m[0].norm() / m[1].norm() - 1.0).abs() < 1e-9);
        }
    }

    #[test]
    fn pixel_noise_degrades_gracefully() {
        // 0.5 px at f = 525 px is about 1e-3 in normalised coordinates.
        let (pts, obs) = synthetic(1e-3, 4);
        let f = factorize(&obs).unwrap();
        let rms = aligned_rms(&f.shape, &pts);
        assert!(rms < 1.5e-3, "shape error {rms} m for 0.5 px noise");
    }

    #[test]
    fn too_few_frames_is_an_error() {
        let (_, obs) = synthetic(0.0, 5);
        assert!(matches!(
            factorize(&obs[..2]),
            Err(FactorizeError::TooFew { .. })
        ));
    }
}
