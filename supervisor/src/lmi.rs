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
//! `tr(F_j^-1 F_ji F_j^-1 F_jl)`, `N(N+1)/2` unknowns (`N(N+1)/2 - 1` for H, plus t; 10 for
//! the flexible joint's N = 4).
//!
//! This is a documented equivalent of an SDP solver (no BLAS/LAPACK needed): the solver only
//! *proposes* `H`; the certificate is proven afterwards from the generalized eigenvalues at every
//! vertex (`linalg::lyapunov_rate`), so an inexact solve can only cost rate, never soundness.
//! Deterministic: the same inputs give the same `H` bit for bit on the same platform.

use nalgebra::{Cholesky, DMatrix, DVector};

#[cfg(test)]
use crate::linalg::M4;
use crate::linalg::{lyapunov_rate, Mat};

/// Unknowns: the `N(N+1)/2 - 1` free entries of H (trace fixed), plus t.
const fn unknowns(n: usize) -> usize {
    n * (n + 1) / 2
}

/// The trace-free basis matrices of H (`N - 1` diagonal, `N(N-1)/2` off-diagonal);
/// `H = I/N + sum z_i E_i`.
fn basis<const N: usize>() -> Vec<Mat<N>> {
    let mut out = Vec::with_capacity(unknowns(N) - 1);
    for i in 0..N - 1 {
        let mut e = Mat::<N>::zeros();
        e[(i, i)] = 1.0;
        e[(N - 1, N - 1)] = -1.0;
        out.push(e);
    }
    for r in 0..N {
        for c in (r + 1)..N {
            let mut e = Mat::<N>::zeros();
            e[(r, c)] = 1.0;
            e[(c, r)] = 1.0;
            out.push(e);
        }
    }
    out
}

/// `I/N`, the start and offset of H.
fn h_start<const N: usize>() -> Mat<N> {
    Mat::<N>::identity() * (1.0 / N as f64)
}

fn h_of<const N: usize>(z: &DVector<f64>, e: &[Mat<N>]) -> Mat<N> {
    let mut h = h_start::<N>();
    for (zi, ei) in z.iter().zip(e) {
        h += ei * *zi;
    }
    h
}

/// One LMI block `F(z) = F0 + sum z_i F_i > 0`.
struct Block<const N: usize> {
    f0: Mat<N>,
    fi: Vec<Mat<N>>,
}

impl<const N: usize> Block<N> {
    fn at(&self, z: &DVector<f64>) -> Mat<N> {
        let mut f = self.f0;
        for (zi, fi) in z.iter().zip(&self.fi) {
            f += fi * *zi;
        }
        f
    }
}

/// Blocks of: `t I - (A'H + HA + delta H) > 0` for each `(A, delta)`, and `H > 0`.
fn blocks<const N: usize>(constraints: &[(Mat<N>, f64)], e: &[Mat<N>]) -> Vec<Block<N>> {
    let nv = unknowns(N);
    let lyap = |a: &Mat<N>, delta: f64, h: &Mat<N>| -(a.transpose() * h + h * a + h * delta);
    let mut out = Vec::with_capacity(constraints.len() + 1);
    for (a, delta) in constraints {
        let mut fi = vec![Mat::<N>::zeros(); nv];
        for (f, ei) in fi.iter_mut().zip(e) {
            *f = lyap(a, *delta, ei);
        }
        fi[nv - 1] = Mat::<N>::identity();
        out.push(Block {
            f0: lyap(a, *delta, &h_start::<N>()),
            fi,
        });
    }
    let mut fi = vec![Mat::<N>::zeros(); nv];
    fi[..nv - 1].copy_from_slice(e);
    out.push(Block {
        f0: h_start::<N>(),
        fi,
    });
    out
}

/// `min t` of the barrier problem above, with its H; `None` if the iteration broke down.
/// Stops early once `t < -stop_below` (feasible with margin).
fn minimize_t<const N: usize>(
    constraints: &[(Mat<N>, f64)],
    stop_below: f64,
) -> Option<(f64, Mat<N>)> {
    let nv = unknowns(N);
    let t_at = nv - 1;
    let e = basis::<N>();
    let bl = blocks(constraints, &e);
    let mut z = DVector::<f64>::zeros(nv);
    // Start: H = I/N, t above the largest eigenvalue of every Lyapunov block.
    let start_t = constraints
        .iter()
        .map(|(a, d)| {
            let h = h_start::<N>();
            let m = a.transpose() * h + h * a + h * *d;
            crate::linalg::sym_eigenvalues(&((m + m.transpose()) * 0.5)).max()
        })
        .fold(f64::NEG_INFINITY, f64::max);
    z[t_at] = start_t.max(0.0) + 1.0;
    let nblocks = bl.len() as f64 * N as f64;
    let mut mu = 1.0;
    let mut p: Vec<Mat<N>> = vec![Mat::<N>::zeros(); nv];
    for _outer in 0..40 {
        for _newton in 0..60 {
            let mut g = DVector::<f64>::zeros(nv);
            g[t_at] = mu;
            let mut hess = DMatrix::<f64>::zeros(nv, nv);
            for b in &bl {
                let f = b.at(&z);
                let inv = Cholesky::new(f)?.inverse();
                for (pi, fi) in p.iter_mut().zip(&b.fi) {
                    *pi = inv * fi;
                }
                for i in 0..nv {
                    g[i] -= p[i].trace();
                    for l in i..nv {
                        let v = (p[i] * p[l]).trace();
                        hess[(i, l)] += v;
                        if l != i {
                            hess[(l, i)] += v;
                        }
                    }
                }
            }
            let step = hess.cholesky()?.solve(&(-&g));
            let decrement = -g.dot(&step);
            if !decrement.is_finite() {
                return None;
            }
            if decrement * 0.5 <= 1e-10 {
                break;
            }
            // Backtracking line search inside the feasible set.
            let phi = |z: &DVector<f64>| -> Option<f64> {
                let mut val = mu * z[t_at];
                for b in &bl {
                    let c = Cholesky::new(b.at(z))?;
                    val -= 2.0 * c.l().diagonal().iter().map(|d| d.ln()).sum::<f64>();
                }
                Some(val)
            };
            let f0 = phi(&z)?;
            let mut s = 1.0;
            loop {
                let zn = &z + &step * s;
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
            if z[t_at] < -stop_below {
                return Some((z[t_at], h_of(&z, &e)));
            }
        }
        if nblocks / mu < 1e-9 {
            break;
        }
        mu *= 8.0;
    }
    Some((z[t_at], h_of(&z, &e)))
}

/// The result of [`best_rate`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gevp<const N: usize = 4> {
    /// The Lyapunov matrix, scaled to `tr H = 1`.
    pub h: Mat<N>,
    /// The decay rate certified for `H` on the bisected vertices: `-max_v lyapunov_rate(A_v, H)`.
    pub decay: f64,
}

/// Largest decay rate `delta` for which some `H` satisfies (L) on `vertices` and, each with its
/// own fixed rate `delta_f` (negative: a growth rate of at most `-delta_f`), on `fixed`;
/// bisection to a relative width `rtol` in `[0, upper]`. `None` when even `delta = 0` (with
/// the fixed set) is infeasible.
pub fn best_rate<const N: usize>(
    vertices: &[Mat<N>],
    fixed: &[(Mat<N>, f64)],
    upper: f64,
    rtol: f64,
) -> Option<Gevp<N>> {
    let feasible = |delta: f64| -> Option<Mat<N>> {
        let mut cons: Vec<(Mat<N>, f64)> = vertices.iter().map(|a| (*a, delta)).collect();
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
