//! The workspace's small dense solvers, in one place: continuous and discrete Lyapunov
//! equations, the continuous algebraic Riccati equation (CARE), the discrete one (DARE) and
//! generalized eigenvalue rates, for any state dimension `N` (const generic).
//!
//! Nothing here is on the cyclic path; these run in `hil design`, at bank load and when an
//! observer is built. There is no maintained pure-Rust crate for these (nalgebra has none);
//! `tests/solvers.rs` cross-checks each against an independent solution (Bartels-Stewart-free
//! Kronecker vectorization with a dense LU for the Lyapunov equations, the Hamiltonian's
//! stable eigenvectors for the CARE, a fixed-point iteration of the Riccati difference
//! equation for the DARE).

use nalgebra::{Cholesky, DMatrix, DVector, SMatrix, SVector, SymmetricEigen};

/// A 4x4 matrix, the flexible joint's size (kept for the tests and the LMI's callers).
pub type M4 = SMatrix<f64, 4, 4>;
/// An `N x N` matrix.
pub type Mat<const N: usize> = SMatrix<f64, N, N>;

// nalgebra's decompositions that need `DimSub` (LU solve, symmetric and general
// eigenvalues) are not available for a generic `Const<N>`; these helpers run them on the
// dynamic copy (the same algorithms, element for element).

fn dynamic<const N: usize>(m: &Mat<N>) -> DMatrix<f64> {
    DMatrix::from_fn(N, N, |r, c| m[(r, c)])
}

/// Eigenvalues of the symmetric matrix `m` (unordered).
pub fn sym_eigenvalues<const N: usize>(m: &Mat<N>) -> DVector<f64> {
    SymmetricEigen::new(dynamic(m)).eigenvalues
}

/// Eigenvalues of `m` (complex).
pub fn eigenvalues<const N: usize>(m: &Mat<N>) -> Vec<nalgebra::Complex<f64>> {
    dynamic(m).complex_eigenvalues().iter().copied().collect()
}

/// `A X = B` by LU with partial pivoting; `None` when `A` is singular.
pub fn solve<const N: usize>(a: &Mat<N>, b: &Mat<N>) -> Option<Mat<N>> {
    let x = dynamic(a).lu().solve(&dynamic(b))?;
    Some(Mat::<N>::from_fn(|r, c| x[(r, c)]))
}

/// `A (x) B` of two `N x N` matrices, as an `N^2 x N^2` dense matrix (`(A (x) B)[(i N + k,
/// j N + l)] = A[(i, j)] B[(k, l)]`).
fn kron<const N: usize>(a: &Mat<N>, b: &Mat<N>) -> DMatrix<f64> {
    DMatrix::from_fn(N * N, N * N, |r, c| a[(r / N, c / N)] * b[(r % N, c % N)])
}

/// `vec(X)` (column-major) back into `X`, symmetrized.
fn unvec_sym<const N: usize>(v: &DVector<f64>) -> Mat<N> {
    let x = Mat::<N>::from_iterator(v.iter().copied());
    (x + x.transpose()) * 0.5
}

/// Solves the continuous Lyapunov equation `A' X + X A + Q = 0` by the Kronecker form
/// `(I (x) A' + A' (x) I) vec(X) = -vec(Q)` (an `N^2 x N^2` LU). `None` when `A` has
/// eigenvalues `l_i + l_j = 0` (the equation is singular).
pub fn lyapunov<const N: usize>(a: &Mat<N>, q: &Mat<N>) -> Option<Mat<N>> {
    let at = a.transpose();
    let i = Mat::<N>::identity();
    let big = kron(&at, &i) + kron(&i, &at);
    let rhs = DVector::from_iterator(N * N, (-q).iter().copied());
    let v = big.lu().solve(&rhs)?;
    Some(unvec_sym(&v))
}

/// Solves the discrete Lyapunov (Stein) equation `M' X M - X + Q = 0` by the Kronecker form
/// `(M' (x) M' - I) vec(X) = -vec(Q)`. `None` when `M` has eigenvalues `l_i l_j = 1`.
pub fn discrete_lyapunov<const N: usize>(m: &Mat<N>, q: &Mat<N>) -> Option<Mat<N>> {
    let mt = m.transpose();
    let big = kron(&mt, &mt) - DMatrix::<f64>::identity(N * N, N * N);
    let rhs = DVector::from_iterator(N * N, (-q).iter().copied());
    let v = big.lu().solve(&rhs)?;
    Some(unvec_sym(&v))
}

/// Stabilizing solution of the continuous algebraic Riccati equation
/// `A'P + PA - P B R^-1 B' P + Q = 0` for a single input, by the matrix sign function of the
/// Hamiltonian (Roberts' method with determinant scaling) followed by Newton-Kleinman steps.
/// Returns `None` when (A, B) is not stabilizable or an iteration fails.
pub fn care<const N: usize>(a: &Mat<N>, b: &SVector<f64, N>, q: &Mat<N>, r: f64) -> Option<Mat<N>> {
    let g = b * b.transpose() / r;
    let n2 = 2 * N;
    let mut z = DMatrix::<f64>::zeros(n2, n2);
    z.view_mut((0, 0), (N, N)).copy_from(a);
    z.view_mut((0, N), (N, N)).copy_from(&(-g));
    z.view_mut((N, 0), (N, N)).copy_from(&(-q));
    z.view_mut((N, N), (N, N)).copy_from(&(-a.transpose()));
    for _ in 0..100 {
        let inv = z.clone().try_inverse()?;
        let det = z.determinant().abs();
        let c = if det.is_finite() && det > 0.0 {
            det.powf(-1.0 / n2 as f64)
        } else {
            1.0
        };
        let next = (&z * c + inv / c) * 0.5;
        let done = (&next - &z).norm() <= 1e-13 * next.norm();
        z = next;
        if done {
            break;
        }
    }
    // The stable invariant subspace [I; P] satisfies (sign + I) [I; P] = 0.
    let block = |r0: usize, c0: usize| Mat::<N>::from_fn(|r, c| z[(r0 + r, c0 + c)]);
    let (w11, w12, w21, w22) = (block(0, 0), block(0, N), block(N, 0), block(N, N));
    let i = Mat::<N>::identity();
    // The least-squares solve of L P = R, L = [W12; W22 + I], R = -[W11 + I; W21], by its
    // normal equations L'L P = L'R (sums over the 2N rows in order, as a dense product does).
    let (w22i, w11i) = (w22 + i, w11 + i);
    let l_at = |k: usize, c: usize| if k < N { w12[(k, c)] } else { w22i[(k - N, c)] };
    let r_at = |k: usize, c: usize| {
        if k < N {
            -w11i[(k, c)]
        } else {
            -w21[(k - N, c)]
        }
    };
    let dot = |f: &dyn Fn(usize, usize) -> f64, r: usize, c: usize| {
        (1..n2).fold(l_at(0, r) * f(0, c), |acc, k| l_at(k, r) * f(k, c) + acc)
    };
    let normal = Mat::<N>::from_fn(|r, c| dot(&l_at, r, c));
    let rhs = Mat::<N>::from_fn(|r, c| dot(&r_at, r, c));
    let p0 = solve(&normal, &rhs)?;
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

/// Stabilizing solution of the discrete Riccati equation in the form
/// `X = A' X (I + G X)^{-1} A + H` (G, H symmetric positive semidefinite) by the
/// structure-preserving doubling algorithm (Chu, Fan, Lin 2005). For the Kalman filter of
/// `x+ = F x + w`, `y = C x + v`: `A = F'`, `G = C' R^-1 C`, `H = Q`.
pub fn dare_sda<const N: usize>(a: &Mat<N>, g: &Mat<N>, h: &Mat<N>) -> Option<Mat<N>> {
    let (mut a, mut g, mut h) = (*a, *g, *h);
    let i = Mat::<N>::identity();
    for _ in 0..200 {
        let winv = (i + g * h).try_inverse()?;
        let a_next = a * winv * a;
        let g_next = g + a * winv * g * a.transpose();
        let h_next = h + a.transpose() * h * winv * a;
        let done = (h_next - h).norm() <= 1e-14 * h_next.norm();
        a = a_next;
        g = (g_next + g_next.transpose()) * 0.5;
        h = (h_next + h_next.transpose()) * 0.5;
        if done {
            return h.iter().all(|v| v.is_finite()).then_some(h);
        }
    }
    None
}

/// Largest `r` with `x'(A'H + HA)x <= r x'Hx` for all x: the largest generalized eigenvalue
/// of `(A'H + HA, H)`, i.e. the exponential rate of `V = x'Hx` along `x' = A x`.
/// `h` must be positive definite.
pub fn lyapunov_rate<const N: usize>(a: &Mat<N>, h: &Mat<N>) -> f64 {
    let l = Cholesky::new(*h).expect("H positive definite").l();
    let linv = l.try_inverse().expect("Cholesky factor invertible");
    let m = a.transpose() * h + h * a;
    let s = linv * m * linv.transpose();
    let s = (s + s.transpose()) * 0.5;
    sym_eigenvalues(&s).max()
}

/// Extreme generalized eigenvalues `(min, max)` of `(P, H)`: `min x'Hx <= x'Px <= max x'Hx`.
pub fn generalized_extremes<const N: usize>(p: &Mat<N>, h: &Mat<N>) -> (f64, f64) {
    let l = Cholesky::new(*h).expect("H positive definite").l();
    let linv = l.try_inverse().expect("Cholesky factor invertible");
    let s = linv * p * linv.transpose();
    let e = sym_eigenvalues(&((s + s.transpose()) * 0.5));
    (e.min(), e.max())
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector4;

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
