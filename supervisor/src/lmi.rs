//! The best certified decay rate of `V = x'Hx` over a set of vertex matrices, by bisection on
//! the rate over LMI feasibility (a generalized eigenvalue problem, GEVP).
//!
//! For closed-loop matrices `A_1..A_N` (the vertices of a mode's box times the ends of the
//! sector of `sin(theta_l)/theta_l`) and a decay rate `delta`, the LMI
//!
//! ```text
//! find H = H' > 0  with  A_v' H + H A_v + delta H < 0   for every vertex v          (L)
//! ```
//!
//! is convex in `H`; by convexity of the rate in the vertex parameters, a solution certifies
//! `V' <= -delta V` on the whole convex hull. The largest feasible `delta` is found by bisection
//! (feasibility is monotone in `delta`). A second vertex set may carry a fixed rate of its own
//! (the global sector with a smaller required decay, so one `H` serves both the regional and the
//! global certificate).
//!
//! Feasibility of (L) is decided by a primal barrier method (Boyd and Vandenberghe, Convex
//! Optimization, 11.3 and 11.6): with `tr H = 1` (the LMI is homogeneous in H),
//!
//! ```text
//! minimize t  s.t.  t I - (A_v' H + H A_v + delta H) > 0 (every v),  H > 0,  tr H = 1
//! ```
//!
//! and (L) is feasible iff the optimum is negative. Each centering step is a damped Newton step
//! on `mu t - sum log det F_j(z)` with the gradient `-tr(F_j^-1 F_ji)` and the Hessian
//! `tr(F_j^-1 F_ji F_j^-1 F_jl)`, 10 unknowns (9 for H, plus t).
//!
//! This is a documented equivalent of an SDP solver (no BLAS/LAPACK needed): the solver only
//! *proposes* `H`; the certificate is proven afterwards from the generalized eigenvalues at every
//! vertex (`linalg::lyapunov_rate`), so an inexact solve can only cost rate, never soundness.
//! Deterministic: the same inputs give the same `H` bit for bit on the same platform.

use nalgebra::{Cholesky, SMatrix, SVector};

use crate::linalg::{lyapunov_rate, M4};

const NV: usize = 10;

/// The nine trace-free basis matrices of H (3 diagonal, 6 off-diagonal); `H = I/4 + sum z_i E_i`.
fn basis() -> [M4; 9] {
    let mut out = [M4::zeros(); 9];
    for (i, e) in out.iter_mut().enumerate().take(3) {
        e[(i, i)] = 1.0;
        e[(3, 3)] = -1.0;
    }
    let mut n = 3;
    for r in 0..4 {
        for c in (r + 1)..4 {
            out[n][(r, c)] = 1.0;
            out[n][(c, r)] = 1.0;
            n += 1;
        }
    }
    out
}

fn h_of(z: &SVector<f64, NV>, e: &[M4; 9]) -> M4 {
    let mut h = M4::identity() * 0.25;
    for (zi, ei) in z.iter().zip(e) {
        h += ei * *zi;
    }
    h
}

/// One LMI block `F(z) = F0 + sum z_i F_i > 0`.
struct Block {
    f0: M4,
    fi: [M4; NV],
}

impl Block {
    fn at(&self, z: &SVector<f64, NV>) -> M4 {
        let mut f = self.f0;
        for (zi, fi) in z.iter().zip(&self.fi) {
            f += fi * *zi;
        }
        f
    }
}

/// Blocks of: `t I - (A'H + HA + delta H) > 0` for each `(A, delta)`, and `H > 0`.
fn blocks(constraints: &[(M4, f64)], e: &[M4; 9]) -> Vec<Block> {
    let lyap = |a: &M4, delta: f64, h: &M4| -(a.transpose() * h + h * a + h * delta);
    let mut out = Vec::with_capacity(constraints.len() + 1);
    for (a, delta) in constraints {
        let mut fi = [M4::zeros(); NV];
        for (f, ei) in fi.iter_mut().zip(e) {
            *f = lyap(a, *delta, ei);
        }
        fi[9] = M4::identity();
        out.push(Block {
            f0: lyap(a, *delta, &(M4::identity() * 0.25)),
            fi,
        });
    }
    let mut fi = [M4::zeros(); NV];
    fi[..9].copy_from_slice(e);
    out.push(Block {
        f0: M4::identity() * 0.25,
        fi,
    });
    out
}

/// `min t` of the barrier problem above, with its H; `None` if the iteration broke down.
/// Stops early once `t < -stop_below` (feasible with margin).
fn minimize_t(constraints: &[(M4, f64)], stop_below: f64) -> Option<(f64, M4)> {
    let e = basis();
    let bl = blocks(constraints, &e);
    let mut z = SVector::<f64, NV>::zeros();
    // Start: H = I/4, t above the largest eigenvalue of every Lyapunov block.
    let start_t = constraints
        .iter()
        .map(|(a, d)| {
            let h = M4::identity() * 0.25;
            let m = a.transpose() * h + h * a + h * *d;
            nalgebra::SymmetricEigen::new((m + m.transpose()) * 0.5)
                .eigenvalues
                .max()
        })
        .fold(f64::NEG_INFINITY, f64::max);
    z[9] = start_t.max(0.0) + 1.0;
    let nblocks = bl.len() as f64 * 4.0;
    let mut mu = 1.0;
    for _outer in 0..40 {
        for _newton in 0..60 {
            let mut g = SVector::<f64, NV>::zeros();
            g[9] = mu;
            let mut hess = SMatrix::<f64, NV, NV>::zeros();
            for b in &bl {
                let f = b.at(&z);
                let inv = Cholesky::new(f)?.inverse();
                let p: Vec<M4> = b.fi.iter().map(|fi| inv * fi).collect();
                for i in 0..NV {
                    g[i] -= p[i].trace();
                    for l in i..NV {
                        let v = (p[i] * p[l]).trace();
                        hess[(i, l)] += v;
                        if l != i {
                            hess[(l, i)] += v;
                        }
                    }
                }
            }
            let step = hess.cholesky()?.solve(&(-g));
            let decrement = -g.dot(&step);
            if !decrement.is_finite() {
                return None;
            }
            if decrement * 0.5 <= 1e-10 {
                break;
            }
            // Backtracking line search inside the feasible set.
            let phi = |z: &SVector<f64, NV>| -> Option<f64> {
                let mut val = mu * z[9];
                for b in &bl {
                    let c = Cholesky::new(b.at(z))?;
                    val -= 2.0 * c.l().diagonal().iter().map(|d| d.ln()).sum::<f64>();
                }
                Some(val)
            };
            let f0 = phi(&z)?;
            let mut s = 1.0;
            loop {
                let zn = z + step * s;
                if let Some(fv) = phi(&zn) {
                    if fv <= f0 - 0.25 * s * decrement {
                        z = zn;
                        break;
                    }
                }
                s *= 0.5;
                if s < 1e-12 {
                    break;
                }
            }
            if s < 1e-12 {
                break;
            }
            if z[9] < -stop_below {
                return Some((z[9], h_of(&z, &e)));
            }
        }
        if nblocks / mu < 1e-9 {
            break;
        }
        mu *= 8.0;
    }
    Some((z[9], h_of(&z, &e)))
}

/// The result of [`best_rate`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gevp {
    /// The Lyapunov matrix, scaled to `tr H = 1`.
    pub h: M4,
    /// The decay rate certified for `H` on the bisected vertices: `-max_v lyapunov_rate(A_v, H)`.
    pub decay: f64,
}

/// Largest decay rate `delta` for which some `H` satisfies (L) on `vertices` and, each with its
/// own fixed rate `delta_f` (negative: a growth rate of at most `-delta_f`), on `fixed`;
/// bisection to a relative width `rtol` in `[0, upper]`. `None` when even `delta = 0` (with
/// the fixed set) is infeasible.
pub fn best_rate(vertices: &[M4], fixed: &[(M4, f64)], upper: f64, rtol: f64) -> Option<Gevp> {
    let feasible = |delta: f64| -> Option<M4> {
        let mut cons: Vec<(M4, f64)> = vertices.iter().map(|a| (*a, delta)).collect();
        cons.extend_from_slice(fixed);
        let (t, h) = minimize_t(&cons, 1e-7)?;
        // The solver's answer is re-checked exactly: every vertex must contract at delta.
        let ok = t < 0.0
            && Cholesky::new(h).is_some()
            && vertices.iter().all(|a| lyapunov_rate(a, &h) < -delta)
            && fixed.iter().all(|(a, d)| lyapunov_rate(a, &h) < -d);
        ok.then_some(h)
    };
    let mut best = feasible(0.0)?;
    let (mut lo, mut hi) = (0.0, upper);
    while hi - lo > rtol * hi.max(1e-9) {
        let mid = 0.5 * (lo + hi);
        match feasible(mid) {
            Some(h) => {
                best = h;
                lo = mid;
            }
            None => hi = mid,
        }
    }
    let decay = -vertices
        .iter()
        .map(|a| lyapunov_rate(a, &best))
        .fold(f64::NEG_INFINITY, f64::max);
    Some(Gevp { h: best, decay })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector4;

    /// One vertex: the best rate is twice the spectral abscissa's distance, `-2 max Re(lambda)`
    /// (H from the Lyapunov equation of `A + (delta/2) I` approaches it).
    #[test]
    fn single_vertex_reaches_twice_the_spectral_abscissa() {
        let a = M4::from_diagonal(&Vector4::new(-1.0, -2.0, -3.0, -4.0))
            + M4::from_fn(|r, c| if c == r + 1 { 0.5 } else { 0.0 });
        let g = best_rate(&[a], &[], 20.0, 1e-6).unwrap();
        assert!((g.decay - 2.0).abs() < 1e-3, "decay {}", g.decay);
        assert!(g.decay < 2.0);
    }

    /// Two vertices (a stiffness range of 4 with damping 3): the common H certifies less than
    /// the easier vertex alone, more than 0, and the result is sound at both.
    #[test]
    fn common_h_of_two_vertices_is_sound() {
        let a1 = M4::new(
            0.0, 1.0, 0.0, 0.0, -2.0, -3.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0, -1.0,
        );
        let a2 = M4::new(
            0.0, 1.0, 0.0, 0.0, -8.0, -3.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0, -1.0,
        );
        let both = best_rate(&[a1, a2], &[], 20.0, 1e-6).unwrap();
        let one = best_rate(&[a1], &[], 20.0, 1e-6).unwrap();
        assert!(both.decay > 0.0 && both.decay <= one.decay + 1e-9);
        for a in [a1, a2] {
            assert!(lyapunov_rate(&a, &both.h) <= -both.decay + 1e-12);
        }
    }

    /// Light damping over a wide stiffness range has no common quadratic Lyapunov function:
    /// by Shorten and Narendra's 2x2 condition, `A1 A2 = [[-8, -0.5], [4, -1.75]]` has negative
    /// real eigenvalues (-4.875 +- 2.79), and a CQLF of the 4x4 pair would restrict to one of
    /// the invariant 2x2 block.
    #[test]
    fn no_common_h_is_reported_as_none() {
        let a = |k: f64| {
            M4::new(
                0.0, 1.0, 0.0, 0.0, -k, -0.5, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0, -1.0,
            )
        };
        assert_eq!(best_rate(&[a(2.0), a(8.0)], &[], 20.0, 1e-6), None);
        assert!(best_rate(&[a(2.0)], &[], 20.0, 1e-6).is_some());
    }

    #[test]
    fn unstable_vertex_is_infeasible() {
        let a = M4::from_diagonal(&Vector4::new(0.5, -2.0, -3.0, -4.0));
        assert_eq!(best_rate(&[a], &[], 20.0, 1e-6), None);
    }
}
