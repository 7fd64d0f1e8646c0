//! CMA-ES's symmetric eigendecomposition: nalgebra's `SymmetricEigen::new`
//! step for step and bit for bit, its hot loop compiled for the CPU.
//!
//! nalgebra reduces `C` to tridiagonal form (Householder reflections, which
//! we call as they are) and then runs implicit QR sweeps with Wilkinson
//! shifts, applying each sweep's Givens rotations to two columns of the
//! eigenvector matrix as it goes. Those rotations are most of the work
//! (`n` rows per rotation, about `n` rotations per sweep, a few sweeps per
//! eigenvalue), and nalgebra's generic code runs them as baseline SSE2,
//! two doubles at a time, whatever the CPU. Here the QR phase is nalgebra's
//! code written out for `f64` (same comparisons, same operations in the
//! same order), its rotation a loop over two contiguous columns that the
//! compiler vectorises for AVX-512F or AVX2 without changing any element's
//! arithmetic (each element is `a c + s b` and `-s a + b c`, each `*` and
//! `+` rounded separately: Rust never fuses them). Results are bitwise
//! nalgebra's on every instruction set (tested).

use common::lockstep::Isa;
use nalgebra::linalg::givens::GivensRotation;
use nalgebra::linalg::{wilkinson_shift, SymmetricTridiagonal};
use nalgebra::{DMatrix, DVector, Matrix2, Vector2};

/// Eigenvalues and eigenvectors (as columns) of the symmetric matrix `m`,
/// of which only the lower triangle is read: bitwise
/// `nalgebra::SymmetricEigen::new(m)`'s `eigenvalues` and `eigenvectors`,
/// in the same order. `m` must be square and not empty (nalgebra panics
/// too).
pub fn symmetric_eigen(isa: Isa, mut m: DMatrix<f64>) -> (DVector<f64>, DMatrix<f64>) {
    assert!(m.is_square(), "symmetric_eigen: a square matrix");
    let dim = m.nrows();
    let m_amax = m.camax();
    if m_amax != 0.0 {
        m.unscale_mut(m_amax);
    }
    let (mut q, mut diag, mut off_diag) = SymmetricTridiagonal::new(m).unpack();
    if dim > 1 {
        qr(isa, &mut q, diag.as_mut_slice(), off_diag.as_mut_slice());
    }
    diag.scale_mut(m_amax);
    (diag, q)
}

/// The QR phase for the instruction set `isa` (results do not depend on it).
fn qr(isa: Isa, q: &mut DMatrix<f64>, diag: &mut [f64], off_diag: &mut [f64]) {
    common::isa_call!(isa, qr_body(
        q: &mut DMatrix<f64>,
        diag: &mut [f64],
        off_diag: &mut [f64],
    ) -> ())
}

/// nalgebra's `f64::default_epsilon()`, the tolerance `SymmetricEigen::new`
/// uses.
const EPS: f64 = f64::EPSILON;

/// nalgebra 0.33's `SymmetricEigen::do_decompose` after the tridiagonal
/// reduction, with eigenvectors and no iteration limit.
#[inline(always)]
fn qr_body(q: &mut DMatrix<f64>, diag: &mut [f64], off_diag: &mut [f64]) {
    let dim = diag.len();
    let (mut start, mut end) = delimit_subproblem(diag, off_diag, dim - 1);
    while end != start {
        let subdim = end - start + 1;
        if subdim > 2 {
            let m = end - 1;
            let n = end;
            let mut vec = Vector2::new(
                diag[start] - wilkinson_shift(diag[m], diag[n], off_diag[m]),
                off_diag[start],
            );
            for i in start..n {
                let j = i + 1;
                let Some((rot, norm)) = GivensRotation::cancel_y(&vec) else {
                    break;
                };
                if i > start {
                    off_diag[i - 1] = norm;
                }
                let (c, s) = (rot.c(), rot.s());
                let (mii, mjj, mij) = (diag[i], diag[j], off_diag[i]);
                let cc = c * c;
                let ss = s * s;
                let cs = c * s;
                let b = cs * 2.0 * mij;
                diag[i] = (cc * mii + ss * mjj) - b;
                diag[j] = (ss * mii + cc * mjj) + b;
                off_diag[i] = cs * (mii - mjj) + mij * (cc - ss);
                if i != n - 1 {
                    vec.x = off_diag[i];
                    vec.y = -s * off_diag[i + 1];
                    off_diag[i + 1] *= c;
                }
                // nalgebra: `rot.inverse().rotate_rows(q.fixed_columns_mut::<2>(i))`.
                rotate_columns(q, i, c, -s);
            }
            if off_diag[m].abs() <= EPS * (diag[m].abs() + diag[n].abs()) {
                end -= 1;
            }
        } else if subdim == 2 {
            let m = Matrix2::new(
                diag[start],
                off_diag[start],
                off_diag[start],
                diag[start + 1],
            );
            let eigvals = m
                .eigenvalues()
                .expect("a symmetric 2x2 matrix has real eigenvalues");
            let basis = Vector2::new(eigvals.x - diag[start + 1], off_diag[start]);
            diag[start] = eigvals[0];
            diag[start + 1] = eigvals[1];
            if let Some((rot, _)) = GivensRotation::try_new(basis.x, basis.y, EPS) {
                rot.rotate_rows(&mut q.fixed_columns_mut::<2>(start));
            }
            end -= 1;
        }
        (start, end) = delimit_subproblem(diag, off_diag, end);
    }
}

/// Columns `i` and `i + 1` of `q` (contiguous in nalgebra's column-major
/// storage), each row `(a, b)` becoming `(a c + s b, -s a + b c)`: the
/// arithmetic of nalgebra's `GivensRotation::rotate_rows` for `f64`.
#[inline(always)]
fn rotate_columns(q: &mut DMatrix<f64>, i: usize, c: f64, s: f64) {
    let rows = q.nrows();
    let (left, right) = q.as_mut_slice().split_at_mut((i + 1) * rows);
    let a = &mut left[i * rows..];
    let b = &mut right[..rows];
    for (a, b) in a.iter_mut().zip(b.iter_mut()) {
        let (x, y) = (*a, *b);
        *a = x * c + s * y;
        *b = -s * x + y * c;
    }
}

/// nalgebra's `SymmetricEigen::delimit_subproblem` for `f64`.
#[inline(always)]
fn delimit_subproblem(diag: &[f64], off_diag: &mut [f64], end: usize) -> (usize, usize) {
    let mut n = end;
    while n > 0 {
        let m = n - 1;
        if off_diag[m].abs() > EPS * (diag[n].abs() + diag[m].abs()) {
            break;
        }
        n -= 1;
    }
    if n == 0 {
        return (0, 0);
    }
    let mut new_start = n - 1;
    while new_start > 0 {
        let m = new_start - 1;
        if off_diag[m] == 0.0 || off_diag[m].abs() <= EPS * (diag[new_start].abs() + diag[m].abs())
        {
            off_diag[m] = 0.0;
            break;
        }
        new_start -= 1;
    }
    (new_start, n)
}

#[cfg(test)]
mod tests {
    use nalgebra::SymmetricEigen;
    use rand::{Rng, SeedableRng};

    use super::*;

    /// A random symmetric matrix `A Aᵀ + shift I` (positive definite for
    /// `shift > 0`).
    fn random_spd(r: &mut rand_chacha::ChaCha8Rng, n: usize, shift: f64) -> DMatrix<f64> {
        let a = DMatrix::from_fn(n, n, |_, _| r.random_range(-1.0..1.0));
        &a * a.transpose() + DMatrix::identity(n, n) * shift
    }

    fn assert_bitwise(isa: Isa, m: &DMatrix<f64>, what: &str) {
        let want = SymmetricEigen::new(m.clone());
        let (values, vectors) = symmetric_eigen(isa, m.clone());
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(
            bits(values.as_slice()),
            bits(want.eigenvalues.as_slice()),
            "{what} on {isa:?}: eigenvalues"
        );
        assert_eq!(
            bits(vectors.as_slice()),
            bits(want.eigenvectors.as_slice()),
            "{what} on {isa:?}: eigenvectors"
        );
    }

    fn isas() -> Vec<Isa> {
        let mut v = vec![Isa::Baseline];
        match Isa::detect() {
            Isa::Avx512 => v.extend([Isa::Avx2, Isa::Avx512]),
            Isa::Avx2 => v.push(Isa::Avx2),
            Isa::Baseline => {}
        }
        v
    }

    #[test]
    fn bitwise_nalgebras_eigendecomposition_on_every_isa() {
        let mut r = rand_chacha::ChaCha8Rng::seed_from_u64(12);
        for isa in isas() {
            for &n in &[1, 2, 3, 4, 5, 8, 17, 31, 64, 200] {
                for shift in [1e-3, 1.0] {
                    let m = random_spd(&mut r, n, shift);
                    assert_bitwise(isa, &m, &format!("random n = {n}, shift {shift}"));
                }
            }
            // Repeated and zero eigenvalues, a diagonal, an ill-conditioned
            // diagonal, the zero matrix, a negative definite one, and one whose
            // upper triangle is garbage (only the lower one is read).
            for n in [1, 2, 3, 10, 40] {
                assert_bitwise(isa, &DMatrix::identity(n, n), "identity");
                assert_bitwise(isa, &DMatrix::zeros(n, n), "zero");
                let d =
                    DMatrix::from_diagonal(&DVector::from_fn(n, |i, _| 10f64.powi(i as i32 % 9)));
                assert_bitwise(isa, &d, "ill-conditioned diagonal");
                let mut rank1 = DMatrix::from_element(n, n, 0.25);
                rank1 += DMatrix::identity(n, n) * 2.0;
                assert_bitwise(isa, &rank1, "identity plus rank one");
                assert_bitwise(isa, &-random_spd(&mut r, n, 0.5), "negative definite");
                let mut lower = random_spd(&mut r, n, 1.0);
                for j in 0..n {
                    for i in 0..j {
                        lower[(i, j)] = r.random_range(-9.0..9.0);
                    }
                }
                assert_bitwise(isa, &lower, "garbage above the diagonal");
            }
        }
    }

    #[test]
    fn a_covariance_from_a_real_run_decomposes_as_nalgebras() {
        // C after many rank-one and rank-mu updates is what CMA-ES feeds it:
        // built here as a sum of outer products with decaying weights.
        let mut r = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let n = 120;
        let mut c = DMatrix::identity(n, n) * 0.5;
        for k in 0..300 {
            let y = DVector::from_fn(n, |i, _| {
                r.random_range(-1.0..1.0) * (1.0 + i as f64 / 10.0)
            });
            c = c * 0.99 + &y * y.transpose() * (0.01 / (1.0 + k as f64 / 50.0));
        }
        for isa in isas() {
            assert_bitwise(isa, &c, "accumulated covariance");
        }
    }
}
