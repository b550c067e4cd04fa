//! Small dense solvers for the 4-state design: Lyapunov, Riccati, generalized eigenvalues.
//!
//! Nothing here is on the cyclic path; these run in `hil design` and at bank load.

use nalgebra::{Cholesky, Matrix4, SMatrix, SVector, SymmetricEigen, Vector4};

pub type M4 = Matrix4<f64>;

/// Solves the continuous Lyapunov equation `A' X + X A + Q = 0` by the Kronecker form
/// `(I (x) A' + A' (x) I) vec(X) = -vec(Q)` (16x16 LU). `None` when `A` has eigenvalues
/// `l_i + l_j = 0` (the equation is singular).
pub fn lyapunov(a: &M4, q: &M4) -> Option<M4> {
    let at = a.transpose();
    let i4 = M4::identity();
    let kron = at.kronecker(&i4) + i4.kronecker(&at);
    let big: SMatrix<f64, 16, 16> = SMatrix::from_iterator(kron.iter().copied());
    let rhs: SVector<f64, 16> = SVector::from_iterator((-q).iter().copied());
    let v = big.lu().solve(&rhs)?;
    let x = M4::from_iterator(v.iter().copied());
    Some((x + x.transpose()) * 0.5)
}

/// Stabilizing solution of the continuous algebraic Riccati equation
/// `A'P + PA - P B R^-1 B' P + Q = 0` for a single input, by the matrix sign function of the
/// Hamiltonian (Roberts' method with determinant scaling) followed by Newton-Kleinman steps.
/// Returns `None` when (A, B) is not stabilizable or an iteration fails.
pub fn care(a: &M4, b: &Vector4<f64>, q: &M4, r: f64) -> Option<M4> {
    let g = b * b.transpose() / r;
    let mut z = SMatrix::<f64, 8, 8>::zeros();
    z.fixed_view_mut::<4, 4>(0, 0).copy_from(a);
    z.fixed_view_mut::<4, 4>(0, 4).copy_from(&(-g));
    z.fixed_view_mut::<4, 4>(4, 0).copy_from(&(-q));
    z.fixed_view_mut::<4, 4>(4, 4).copy_from(&(-a.transpose()));
    for _ in 0..100 {
        let inv = z.try_inverse()?;
        let det = z.determinant().abs();
        let c = if det.is_finite() && det > 0.0 {
            det.powf(-1.0 / 8.0)
        } else {
            1.0
        };
        let next = (z * c + inv / c) * 0.5;
        let done = (next - z).norm() <= 1e-13 * next.norm();
        z = next;
        if done {
            break;
        }
    }
    // The stable invariant subspace [I; P] satisfies (sign + I) [I; P] = 0.
    let w11 = z.fixed_view::<4, 4>(0, 0).into_owned();
    let w12 = z.fixed_view::<4, 4>(0, 4).into_owned();
    let w21 = z.fixed_view::<4, 4>(4, 0).into_owned();
    let w22 = z.fixed_view::<4, 4>(4, 4).into_owned();
    let i4 = M4::identity();
    let mut lhs = SMatrix::<f64, 8, 4>::zeros();
    lhs.fixed_view_mut::<4, 4>(0, 0).copy_from(&w12);
    lhs.fixed_view_mut::<4, 4>(4, 0).copy_from(&(w22 + i4));
    let mut rhs = SMatrix::<f64, 8, 4>::zeros();
    rhs.fixed_view_mut::<4, 4>(0, 0).copy_from(&(-(w11 + i4)));
    rhs.fixed_view_mut::<4, 4>(4, 0).copy_from(&(-w21));
    let normal = lhs.transpose() * lhs;
    let p0 = normal.lu().solve(&(lhs.transpose() * rhs))?;
    let mut p = (p0 + p0.transpose()) * 0.5;
    // Newton-Kleinman refinement: P_{k+1} solves (A - B K_k)' P + P (A - B K_k) + Q + K_k' R K_k = 0.
    for _ in 0..4 {
        let k = b.transpose() * p / r;
        let acl = a - b * k;
        let rhs = q + k.transpose() * k * r;
        p = lyapunov(&acl, &rhs)?;
    }
    let residual = a.transpose() * p + p * a - p * g * p + q;
    if !residual.iter().all(|v| v.is_finite()) || residual.norm() > 1e-6 * (1.0 + p.norm()) {
        return None;
    }
    Cholesky::new(p)?;
    Some(p)
}

/// Largest `r` with `x'(A'H + HA)x <= r x'Hx` for all x: the largest generalized eigenvalue
/// of `(A'H + HA, H)`, i.e. the exponential rate of `V = x'Hx` along `x' = A x`.
/// `h` must be positive definite.
pub fn lyapunov_rate(a: &M4, h: &M4) -> f64 {
    let l = Cholesky::new(*h).expect("H positive definite").l();
    let linv = l.try_inverse().expect("Cholesky factor invertible");
    let m = a.transpose() * h + h * a;
    let s = linv * m * linv.transpose();
    let s = (s + s.transpose()) * 0.5;
    SymmetricEigen::new(s).eigenvalues.max()
}

/// Extreme generalized eigenvalues `(min, max)` of `(P, H)`: `min x'Hx <= x'Px <= max x'Hx`.
pub fn generalized_extremes(p: &M4, h: &M4) -> (f64, f64) {
    let l = Cholesky::new(*h).expect("H positive definite").l();
    let linv = l.try_inverse().expect("Cholesky factor invertible");
    let s = linv * p * linv.transpose();
    let e = SymmetricEigen::new((s + s.transpose()) * 0.5).eigenvalues;
    (e.min(), e.max())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn a_test() -> M4 {
        M4::new(
            0.0, 1.0, 0.0, 0.0, -48.6, -1.25, 48.6, 0.0, 0.0, 0.0, 0.0, 1.0, 1.95, 0.0, -2.28, 0.0,
        )
    }

    #[test]
    fn lyapunov_satisfies_its_equation() {
        let a = a_test()
            - Vector4::new(0.0, 21.6, 0.0, 0.0) * nalgebra::RowVector4::new(1.0, 0.5, 1.0, 0.5);
        let q = M4::identity();
        let x = lyapunov(&a, &q).unwrap();
        let res = a.transpose() * x + x * a + q;
        assert!(res.norm() < 1e-9, "residual {}", res.norm());
    }

    #[test]
    fn care_matches_scalar_closed_form() {
        // Scalar-like decoupled case: diagonal A, B = e1: p = r(a + sqrt(a^2 + q/r)) for the first state.
        let a = M4::from_diagonal(&Vector4::new(1.0, -1.0, -2.0, -3.0));
        let b = Vector4::new(1.0, 0.0, 0.0, 0.0);
        let p = care(&a, &b, &M4::identity(), 2.0).unwrap();
        let expected = 2.0 * (1.0 + (1.0f64 + 0.5).sqrt());
        assert!(
            (p[(0, 0)] - expected).abs() < 1e-9,
            "{} vs {}",
            p[(0, 0)],
            expected
        );
        assert!((p[(1, 1)] - 0.5).abs() < 1e-9);
    }

    #[test]
    fn care_residual_is_zero_on_flexible_joint() {
        let a = a_test();
        let b = Vector4::new(0.0, 21.6, 0.0, 0.0);
        let q = M4::from_diagonal(&Vector4::new(10.0, 1.0, 10.0, 1.0));
        let p = care(&a, &b, &q, 1.0).unwrap();
        let g = b * b.transpose();
        let res = a.transpose() * p + p * a - p * g * p + q;
        assert!(res.norm() < 1e-8);
        let k = b.transpose() * p;
        let acl = a - b * k;
        assert!(acl.complex_eigenvalues().iter().all(|l| l.re < 0.0));
    }

    #[test]
    fn rate_of_scaled_identity_is_exact() {
        let a = M4::identity() * -3.0;
        let h = M4::from_diagonal(&Vector4::new(1.0, 2.0, 3.0, 4.0));
        assert!((lyapunov_rate(&a, &h) + 6.0).abs() < 1e-12);
    }
}
