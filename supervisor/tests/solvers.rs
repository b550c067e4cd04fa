//! The dense solvers of `supervisor::linalg`, each checked against an independent solution
//! (no maintained pure-Rust crate solves these; nalgebra has none):
//!
//! - continuous Lyapunov `A'X + XA + Q = 0` (Kronecker + LU) against Smith's iteration on its
//!   Cayley transform (`A_d = (I - A)^-1 (I + A)`, `Q_d = 2 (I - A)^-T Q (I - A)^-1`, whose
//!   discrete solution is the continuous one);
//! - discrete Lyapunov `M'XM - X + Q = 0` (Kronecker + LU) against Smith's series
//!   `sum_k (M')^k Q M^k`;
//! - the CARE (sign function + Newton-Kleinman) against plain Kleinman iteration from the zero
//!   gain (each step a Lyapunov solve by Smith's iteration) on a stable A;
//! - the DARE (doubling) against the Riccati difference equation iterated to its fixed point.
//!
//! For N = 3 and N = 4 (the two shipped plants' sizes), on random stable systems.

use nalgebra::{SMatrix, SVector};
use proptest::prelude::*;
use supervisor::linalg;

type Mat<const N: usize> = SMatrix<f64, N, N>;

/// `sum_k (M')^k Q M^k` until the terms vanish; `M` must be Schur stable.
fn smith<const N: usize>(m: &Mat<N>, q: &Mat<N>) -> Mat<N> {
    let mut x = *q;
    let mut term = *q;
    for _ in 0..200_000 {
        term = m.transpose() * term * m;
        x += term;
        if term.norm() <= 1e-18 * x.norm() {
            break;
        }
    }
    x
}

/// The continuous Lyapunov solution by the Cayley transform and [`smith`].
fn lyapunov_by_cayley<const N: usize>(a: &Mat<N>, q: &Mat<N>) -> Mat<N> {
    let i = Mat::<N>::identity();
    let inv = (i - a).try_inverse().unwrap();
    let ad = inv * (i + a);
    let qd = inv.transpose() * q * inv * 2.0;
    smith(&ad, &qd)
}

/// A random stable matrix: `-s I + 0.5 R` shifted so its spectral abscissa is below `-0.2`.
fn stable<const N: usize>(entries: &[f64]) -> Mat<N> {
    let r = Mat::<N>::from_fn(|i, j| entries[i * N + j]);
    let mut a = r;
    let abscissa = linalg::eigenvalues(&a)
        .iter()
        .map(|l| l.re)
        .fold(f64::NEG_INFINITY, f64::max);
    a -= Mat::<N>::identity() * (abscissa + 0.2 + entries[0].abs());
    a
}

fn rel(a: f64, scale: f64) -> f64 {
    a / (1.0 + scale)
}

fn check_lyapunov<const N: usize>(e: &[f64]) -> Result<(), TestCaseError> {
    let a = stable::<N>(e);
    let q = Mat::<N>::identity() + Mat::<N>::from_fn(|i, j| 0.1 * e[(i + j) % e.len()].abs());
    let q = (q + q.transpose()) * 0.5;
    let x = linalg::lyapunov(&a, &q).unwrap();
    let y = lyapunov_by_cayley(&a, &q);
    prop_assert!(
        rel((x - y).norm(), y.norm()) < 1e-7,
        "Kronecker {x} vs Cayley-Smith {y}"
    );
    Ok(())
}

fn check_discrete<const N: usize>(e: &[f64]) -> Result<(), TestCaseError> {
    // Scaled into the unit disc.
    let a = stable::<N>(e);
    let rho = linalg::eigenvalues(&(a * 0.05 + Mat::<N>::identity()))
        .iter()
        .map(|l| l.norm())
        .fold(0.0, f64::max);
    let m = (a * 0.05 + Mat::<N>::identity()) * (0.95 / rho.max(1e-9)).min(1.0);
    let q = Mat::<N>::identity();
    let x = linalg::discrete_lyapunov(&m, &q).unwrap();
    let y = smith(&m, &q);
    prop_assert!(
        rel((x - y).norm(), y.norm()) < 1e-7,
        "Kronecker {x} vs Smith {y}"
    );
    Ok(())
}

fn check_care<const N: usize>(e: &[f64]) -> Result<(), TestCaseError> {
    let a = stable::<N>(e);
    let b = SVector::<f64, N>::from_fn(|i, _| 1.0 + 0.5 * e[i].abs());
    let q = Mat::<N>::identity();
    let r = 0.5;
    let p = linalg::care(&a, &b, &q, r).unwrap();
    // Kleinman from K = 0 (A is stable), each step by the Cayley-Smith Lyapunov solution.
    let mut k = SMatrix::<f64, 1, N>::zeros();
    let mut pk = Mat::<N>::zeros();
    for _ in 0..30 {
        let acl = a - b * k;
        pk = lyapunov_by_cayley(&acl, &(q + k.transpose() * k * r));
        k = b.transpose() * pk / r;
    }
    prop_assert!(
        rel((p - pk).norm(), pk.norm()) < 1e-6,
        "sign function {p} vs Kleinman {pk}"
    );
    Ok(())
}

fn check_dare<const N: usize>(e: &[f64]) -> Result<(), TestCaseError> {
    let a = stable::<N>(e);
    let f = Mat::<N>::identity() + a * 0.01;
    let mut c = Mat::<N>::zeros();
    c[(0, 0)] = 1.0;
    let g = c.transpose() * c * 1e2;
    let q = Mat::<N>::identity() * 1e-3;
    // The Kalman form: P = F P F' - F P C'(C P C' + R)^-1 C P F' + Q, i.e. the doubling
    // algorithm's X = A' X (I + G X)^-1 A + H with A = F', G = C' R^-1 C, H = Q.
    let p = linalg::dare_sda(&f.transpose(), &g, &q).unwrap();
    let mut pk = q;
    for _ in 0..200_000 {
        let next =
            f * pk * (Mat::<N>::identity() + g * pk).try_inverse().unwrap() * f.transpose() + q;
        let done = (next - pk).norm() <= 1e-15 * next.norm();
        pk = (next + next.transpose()) * 0.5;
        if done {
            break;
        }
    }
    prop_assert!(
        rel((p - pk).norm(), pk.norm()) < 1e-7,
        "doubling {p} vs iteration {pk}"
    );
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 40, ..ProptestConfig::default() })]

    #[test]
    fn lyapunov_matches_cayley_smith(e in prop::collection::vec(-2.0f64..2.0, 16)) {
        check_lyapunov::<3>(&e)?;
        check_lyapunov::<4>(&e)?;
    }

    #[test]
    fn discrete_lyapunov_matches_smith(e in prop::collection::vec(-2.0f64..2.0, 16)) {
        check_discrete::<3>(&e)?;
        check_discrete::<4>(&e)?;
    }

    #[test]
    fn care_matches_kleinman(e in prop::collection::vec(-2.0f64..2.0, 16)) {
        check_care::<3>(&e)?;
        check_care::<4>(&e)?;
    }

    #[test]
    fn dare_matches_the_riccati_iteration(e in prop::collection::vec(-2.0f64..2.0, 16)) {
        check_dare::<3>(&e)?;
        check_dare::<4>(&e)?;
    }
}
