//! The project's one Levenberg–Marquardt loop, shared by bundle adjustment,
//! the single-camera pose solve and the arm's inverse kinematics.
//!
//! Each solver describes its problem through [`LmProblem`] (linearise,
//! solve the damped system, cost a candidate, accept it); [`minimise`]
//! owns the damping schedule and the stopping rules.
//!
//! Why not the `levenberg-marquardt` crate: it asks for the residual
//! vector and a dense Jacobian, and solves the damped system itself. Bundle
//! adjustment solves it through the Schur complement over the cameras (the
//! points eliminated block by block), which that interface cannot express,
//! and the robust (Huber) weights change between linearisations.

/// How the damping factor lambda moves.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LmDamping {
    /// First lambda.
    pub initial: f64,
    /// What an accepted step does to lambda.
    pub shrink: Shrink,
    /// After a step that raised the cost, lambda is multiplied by this.
    pub grow_on_worse: f64,
    /// After a system that could not be solved (not positive definite),
    /// lambda is multiplied by this.
    pub grow_on_singular: f64,
    /// Damped solves tried per linearisation before giving up.
    pub tries: usize,
    /// Lambda never shrinks below this.
    pub floor: f64,
}

/// How an accepted step shrinks lambda. The two forms round differently
/// in the last bit; each solver keeps the one it was tuned with, so its
/// results stay bit-identical.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Shrink {
    /// lambda / d.
    DivideBy(f64),
    /// lambda * f.
    MultiplyBy(f64),
}

impl Shrink {
    fn apply(self, lambda: f64) -> f64 {
        match self {
            Shrink::DivideBy(d) => lambda / d,
            Shrink::MultiplyBy(f) => lambda * f,
        }
    }
}

/// A least-squares problem as [`minimise`] drives it. The problem keeps its
/// own current estimate and at most one candidate.
pub trait LmProblem {
    /// Linearises at the current estimate, whose cost is `cost`. Returning
    /// false stops the loop (converged, or stalled by the problem's own rule).
    fn linearise(&mut self, cost: f64) -> bool;
    /// Solves the system damped by `lambda` and stores the candidate it
    /// leads to; returns its cost, or None when the damped system cannot be
    /// solved.
    fn candidate(&mut self, lambda: f64) -> Option<f64>;
    /// Makes the stored candidate the current estimate.
    fn accept(&mut self);
}

/// What [`minimise`] did.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LmOutcome {
    /// Accepted steps.
    pub iterations: usize,
    /// Cost of the final estimate.
    pub cost: f64,
}

/// Minimises `problem` from its current estimate (of cost `initial_cost`)
/// for at most `max_iterations` linearisations. A step is accepted when it
/// lowers the cost; the loop stops when no damped step does, when the
/// problem's `linearise` says so, or after an accepted step that lowered
/// the cost by less than the fraction `tolerance` (0 never stops early).
pub fn minimise<P: LmProblem>(
    problem: &mut P,
    initial_cost: f64,
    max_iterations: usize,
    tolerance: f64,
    damping: &LmDamping,
) -> LmOutcome {
    let mut out = LmOutcome {
        iterations: 0,
        cost: initial_cost,
    };
    let mut lambda = damping.initial;
    for _ in 0..max_iterations {
        if !problem.linearise(out.cost) {
            break;
        }
        let mut accepted = false;
        for _ in 0..damping.tries {
            let Some(c2) = problem.candidate(lambda) else {
                lambda *= damping.grow_on_singular;
                continue;
            };
            if c2 < out.cost {
                let rel = (out.cost - c2) / out.cost.max(1e-300);
                problem.accept();
                out.cost = c2;
                out.iterations += 1;
                lambda = damping.shrink.apply(lambda).max(damping.floor);
                if rel < tolerance {
                    return out;
                }
                accepted = true;
                break;
            }
            lambda *= damping.grow_on_worse;
        }
        if !accepted {
            break;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Rosenbrock's function as residuals (1 - x, 10 (y - x^2)).
    struct Rosenbrock {
        x: [f64; 2],
        next: [f64; 2],
        jtj: [[f64; 2]; 2],
        g: [f64; 2],
    }

    fn cost(x: [f64; 2]) -> f64 {
        (1.0 - x[0]).powi(2) + (10.0 * (x[1] - x[0] * x[0])).powi(2)
    }

    impl LmProblem for Rosenbrock {
        fn linearise(&mut self, cost: f64) -> bool {
            let [x, y] = self.x;
            let r = [1.0 - x, 10.0 * (y - x * x)];
            let j = [[-1.0, 0.0], [-20.0 * x, 10.0]];
            for a in 0..2 {
                self.g[a] = -(j[0][a] * r[0] + j[1][a] * r[1]);
                for b in 0..2 {
                    self.jtj[a][b] = j[0][a] * j[0][b] + j[1][a] * j[1][b];
                }
            }
            cost > 1e-24
        }
        fn candidate(&mut self, lambda: f64) -> Option<f64> {
            let a = [
                [self.jtj[0][0] * (1.0 + lambda), self.jtj[0][1]],
                [self.jtj[1][0], self.jtj[1][1] * (1.0 + lambda)],
            ];
            let det = a[0][0] * a[1][1] - a[0][1] * a[1][0];
            if det.abs() < 1e-300 {
                return None;
            }
            let dx = (a[1][1] * self.g[0] - a[0][1] * self.g[1]) / det;
            let dy = (a[0][0] * self.g[1] - a[1][0] * self.g[0]) / det;
            self.next = [self.x[0] + dx, self.x[1] + dy];
            Some(cost(self.next))
        }
        fn accept(&mut self) {
            self.x = self.next;
        }
    }

    const DAMPING: LmDamping = LmDamping {
        initial: 1e-3,
        shrink: Shrink::DivideBy(3.0),
        grow_on_worse: 4.0,
        grow_on_singular: 10.0,
        tries: 10,
        floor: 1e-9,
    };

    #[test]
    fn minimise_finds_the_rosenbrock_valley_floor() {
        let mut p = Rosenbrock {
            x: [-1.2, 1.0],
            next: [0.0; 2],
            jtj: [[0.0; 2]; 2],
            g: [0.0; 2],
        };
        let c0 = cost(p.x);
        let out = minimise(&mut p, c0, 200, 0.0, &DAMPING);
        assert!(out.cost < 1e-12, "cost {}", out.cost);
        assert!(
            (p.x[0] - 1.0).abs() < 1e-5 && (p.x[1] - 1.0).abs() < 1e-5,
            "{:?}",
            p.x
        );
        assert!(out.iterations > 3);
        assert_eq!(out.cost, cost(p.x));
    }

    #[test]
    fn minimise_stops_early_at_the_tolerance_and_never_raises_the_cost() {
        let start = [-1.2, 1.0];
        let mut loose = Rosenbrock {
            x: start,
            next: [0.0; 2],
            jtj: [[0.0; 2]; 2],
            g: [0.0; 2],
        };
        let out = minimise(&mut loose, cost(start), 200, 0.5, &DAMPING);
        assert!(out.cost <= cost(start));
        let mut tight = Rosenbrock {
            x: start,
            next: [0.0; 2],
            jtj: [[0.0; 2]; 2],
            g: [0.0; 2],
        };
        let full = minimise(&mut tight, cost(start), 200, 0.0, &DAMPING);
        assert!(out.iterations < full.iterations, "{out:?} vs {full:?}");
    }
}
