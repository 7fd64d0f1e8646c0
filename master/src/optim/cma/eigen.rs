//! CMA-ES's symmetric eigendecomposition: nalgebra's `SymmetricEigen::new`
//! step for step and bit for bit, compiled for the CPU.
//!
//! nalgebra reduces `C` to tridiagonal form by Householder reflections,
//! builds the orthogonal `Q` from them, and then runs implicit QR sweeps
//! with Wilkinson shifts, applying each sweep's Givens rotations to two
//! columns of `Q` as it goes. Its generic code runs all of this as baseline
//! SSE2, two doubles at a time, whatever the CPU, and this is most of
//! CMA-ES's cost at n = 200. Here the three phases are nalgebra 0.33's code
//! written out for `f64` on column-major slices: the same comparisons and
//! the same operations in the same order (its dot product's eight partial
//! sums combined as it combines them, its `axpy`'s `a x + y`, its rotation's
//! `a c + s b` and `-s a + b c`), each `*` and `+` rounded separately (Rust
//! never fuses them), so that compiling it for AVX-512F or AVX2 changes how
//! many elements one instruction handles and no element's arithmetic.
//! Results are bitwise nalgebra's on every instruction set (tested, also
//! phase by phase).

use common::lockstep::Isa;
use nalgebra::linalg::givens::GivensRotation;
use nalgebra::linalg::wilkinson_shift;
use nalgebra::{ComplexField, DMatrix, DVector, Matrix2, Vector2};

/// Eigenvalues and eigenvectors (as columns) of the symmetric matrix `m`,
/// of which only the lower triangle is read: bitwise
/// `nalgebra::SymmetricEigen::new(m)`'s `eigenvalues` and `eigenvectors`,
/// in the same order. `m` must be square and not empty (nalgebra panics
/// too).
pub fn symmetric_eigen(isa: Isa, m: DMatrix<f64>) -> (DVector<f64>, DMatrix<f64>) {
    assert!(m.is_square(), "symmetric_eigen: a square matrix");
    assert!(m.nrows() > 0, "symmetric_eigen: an empty matrix");
    common::isa_call!(isa, decompose(isa: Isa, m: DMatrix<f64>) -> (DVector<f64>, DMatrix<f64>))
}

/// nalgebra 0.33's `SymmetricEigen::do_decompose` with eigenvectors and no
/// iteration limit.
#[inline(always)]
fn decompose(isa: Isa, mut m: DMatrix<f64>) -> (DVector<f64>, DMatrix<f64>) {
    let dim = m.nrows();
    let m_amax = m.camax();
    if m_amax != 0.0 {
        m.unscale_mut(m_amax);
    }
    let off = tridiagonalize(isa, m.as_mut_slice(), dim);
    let mut q = DMatrix::identity(dim, dim);
    assemble_q(isa, q.as_mut_slice(), m.as_slice(), &off, dim);
    let mut diag = DVector::from_fn(dim, |i, _| m[(i, i)]);
    let mut off_diag: Vec<f64> = off.iter().map(|v| v.abs()).collect();
    if dim > 1 {
        qr_body(&mut q, diag.as_mut_slice(), &mut off_diag);
    }
    diag.scale_mut(m_amax);
    (diag, q)
}

/// nalgebra's `dotc` for `f64` vectors of a dynamic length: eight partial
/// sums over blocks of eight, added to `+0` in pairs (0 and 4, 1 and 5, ...),
/// then the remainder one by one. The compiler keeps the eight partial sums
/// in 128-bit registers whatever the target, so the wider instruction sets
/// spell them out: one AVX-512 register, or two AVX2 ones, lane `l` holding
/// partial sum `l` (separate multiply and add, as in the scalar code).
#[inline(always)]
fn dot(isa: Isa, x: &[f64], y: &[f64]) -> f64 {
    debug_assert_eq!(x.len(), y.len(), "dot: lengths");
    let n = x.len();
    let (x, y) = (&x[..n], &y[..n]);
    let blocks = n / 8;
    #[cfg(target_arch = "x86_64")]
    let acc = match isa {
        // SAFETY: `Isa::detect` returns these only when the CPU has the
        // feature; the loads stay inside the first `8 blocks` elements.
        Isa::Avx512 => unsafe { partial_sums_avx512(x, y, blocks) },
        Isa::Avx2 => unsafe { partial_sums_avx2(x, y, blocks) },
        Isa::Baseline => partial_sums(x, y, blocks),
    };
    #[cfg(not(target_arch = "x86_64"))]
    let acc = {
        let _ = isa;
        partial_sums(x, y, blocks)
    };
    let mut res = 0.0;
    res += acc[0] + acc[4];
    res += acc[1] + acc[5];
    res += acc[2] + acc[6];
    res += acc[3] + acc[7];
    for k in blocks * 8..n {
        res += x[k] * y[k];
    }
    res
}

/// The eight partial sums of [`dot`] over the first `blocks` blocks.
#[inline(always)]
fn partial_sums(x: &[f64], y: &[f64], blocks: usize) -> [f64; 8] {
    let mut acc = [0.0f64; 8];
    for b in 0..blocks {
        for l in 0..8 {
            acc[l] += x[b * 8 + l] * y[b * 8 + l];
        }
    }
    acc
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn partial_sums_avx512(x: &[f64], y: &[f64], blocks: usize) -> [f64; 8] {
    use std::arch::x86_64::*;
    assert!(x.len() >= blocks * 8 && y.len() >= blocks * 8);
    let mut acc = _mm512_setzero_pd();
    for b in 0..blocks {
        // SAFETY: in bounds by the assertion.
        let (xb, yb) = unsafe {
            (
                _mm512_loadu_pd(x.as_ptr().add(b * 8)),
                _mm512_loadu_pd(y.as_ptr().add(b * 8)),
            )
        };
        acc = _mm512_add_pd(acc, _mm512_mul_pd(xb, yb));
    }
    let mut out = [0.0f64; 8];
    // SAFETY: `out` holds eight doubles.
    unsafe { _mm512_storeu_pd(out.as_mut_ptr(), acc) };
    out
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
unsafe fn partial_sums_avx2(x: &[f64], y: &[f64], blocks: usize) -> [f64; 8] {
    use std::arch::x86_64::*;
    assert!(x.len() >= blocks * 8 && y.len() >= blocks * 8);
    let (mut lo, mut hi) = (_mm256_setzero_pd(), _mm256_setzero_pd());
    for b in 0..blocks {
        // SAFETY: in bounds by the assertion.
        unsafe {
            let (xp, yp) = (x.as_ptr().add(b * 8), y.as_ptr().add(b * 8));
            lo = _mm256_add_pd(lo, _mm256_mul_pd(_mm256_loadu_pd(xp), _mm256_loadu_pd(yp)));
            hi = _mm256_add_pd(
                hi,
                _mm256_mul_pd(_mm256_loadu_pd(xp.add(4)), _mm256_loadu_pd(yp.add(4))),
            );
        }
    }
    let mut out = [0.0f64; 8];
    // SAFETY: `out` holds eight doubles.
    unsafe {
        _mm256_storeu_pd(out.as_mut_ptr(), lo);
        _mm256_storeu_pd(out.as_mut_ptr().add(4), hi);
    }
    out
}

/// nalgebra's `axpy(a, x, 1)` for `f64`: `y ← (a x) + y`.
#[inline(always)]
fn axpy(y: &mut [f64], a: f64, x: &[f64]) {
    for (y, x) in y.iter_mut().zip(x) {
        *y += a * x;
    }
}

/// nalgebra's `householder::reflection_axis_mut` for an `f64` column: the
/// reflection's signed norm and whether it is not the identity.
#[inline(always)]
fn reflection_axis(isa: Isa, column: &mut [f64]) -> (f64, bool) {
    let sq_norm = 0.0 + dot(isa, column, column);
    let norm = sq_norm.sqrt();
    let (modulus, sign) = column[0].to_exp();
    let signed_norm = sign * norm;
    let factor = (sq_norm + modulus * norm) * 2.0;
    column[0] += signed_norm;
    if factor != 0.0 {
        let f = factor.sqrt();
        column.iter_mut().for_each(|e| *e /= f);
        // nalgebra normalises a second time.
        let n = (0.0 + dot(isa, column, column)).sqrt();
        column.iter_mut().for_each(|e| *e /= n);
        (-signed_norm, true)
    } else {
        (signed_norm, false)
    }
}

/// nalgebra's `SymmetricTridiagonal::new` on the column-major `dim × dim`
/// matrix `a` (lower triangle): leaves the reflection axes below the
/// diagonal and the tridiagonal matrix's diagonal on it, and returns the
/// off-diagonal (signed, as nalgebra keeps it).
#[inline(always)]
fn tridiagonalize(isa: Isa, a: &mut [f64], dim: usize) -> Vec<f64> {
    let mut off = vec![0.0; dim.saturating_sub(1)];
    let mut p = vec![0.0; dim.saturating_sub(1)];
    for i in 0..dim.saturating_sub(1) {
        let len = dim - i - 1;
        // The axis: column i below the diagonal; the block: rows and
        // columns i + 1.. (column j of the block starts at `blk(j)`).
        let (left, block) = a.split_at_mut((i + 1) * dim);
        let axis = &mut left[i * dim + i + 1..(i + 1) * dim];
        let (norm, not_zero) = reflection_axis(isa, axis);
        off[i] = norm;
        if !not_zero {
            continue;
        }
        let axis = &*axis;
        let blk = |j: usize| j * dim + i + 1;
        let p = &mut p[i..];
        // p ← 2 M axis (nalgebra's `hegemv` with β = 0, M read from its
        // lower triangle column by column).
        let alpha = 2.0;
        {
            let col0 = &block[blk(0)..blk(0) + len];
            let a0 = alpha * axis[0];
            for (pk, mk) in p.iter_mut().zip(col0) {
                *pk = a0 * mk;
            }
            p[0] += alpha * dot(isa, &col0[1..], &axis[1..]);
            for j in 1..len {
                let col = &block[blk(j)..blk(j) + len];
                let d = dot(isa, &col[j..], &axis[j..]);
                let val = axis[j];
                p[j] += alpha * d;
                axpy(&mut p[j + 1..], alpha * val, &col[j + 1..]);
            }
        }
        let d = dot(isa, axis, p);
        // M ← M - p axisᵀ - axis pᵀ + 2 d axis axisᵀ, lower triangle:
        // nalgebra's three `hegerc` one after the other, each an `axpy` per
        // column, `col ← (α y_j) x + col`. Every element gets the three
        // updates in that order whichever way they are interleaved, so
        // they run column by column, all three on each element at once:
        // one pass over the triangle instead of three.
        let p = &*p;
        let two_d = d * 2.0;
        for j in 0..len {
            let col = &mut block[blk(j) + j..blk(j) + len];
            // nalgebra's `α y_j` with α = -1, kept a product (the same bits
            // as a negation for every number, and nalgebra's for NaN too).
            #[allow(clippy::neg_multiply)]
            let (s_p, s_axis_p, s_axis) = (-1.0 * axis[j], -1.0 * p[j], two_d * axis[j]);
            for ((e, &pk), &vk) in col.iter_mut().zip(&p[j..]).zip(&axis[j..]) {
                *e += s_p * pk;
                *e += s_axis_p * vk;
                *e += s_axis * vk;
            }
        }
    }
    off
}

/// nalgebra's `householder::assemble_q`: `q` (the identity on entry)
/// becomes the product of the reflections whose axes `tri` holds below its
/// diagonal, with the signs of `off`.
#[inline(always)]
fn assemble_q(isa: Isa, q: &mut [f64], tri: &[f64], off: &[f64], dim: usize) {
    for i in (0..dim.saturating_sub(1)).rev() {
        let axis = &tri[i * dim + i + 1..(i + 1) * dim];
        let sign = ComplexField::signum(off[i]);
        let m_two = sign * -2.0;
        for c in i..dim {
            let col = &mut q[c * dim + i + 1..(c + 1) * dim];
            let factor = (dot(isa, axis, col) - 0.0) * m_two;
            if sign != 0.0 {
                for (y, x) in col.iter_mut().zip(axis) {
                    *y = factor * x + sign * *y;
                }
            } else {
                for (y, x) in col.iter_mut().zip(axis) {
                    *y = factor * x;
                }
            }
        }
    }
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

    fn bits(v: &[f64]) -> Vec<u64> {
        v.iter().map(|x| x.to_bits()).collect()
    }

    fn assert_bitwise(isa: Isa, m: &DMatrix<f64>, what: &str) {
        let want = SymmetricEigen::new(m.clone());
        let (values, vectors) = symmetric_eigen(isa, m.clone());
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
    fn the_tridiagonal_reduction_and_q_are_nalgebras_bitwise() {
        use nalgebra::linalg::SymmetricTridiagonal;
        let mut r = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        for isa in isas() {
            for n in [1, 2, 3, 9, 16, 33, 100] {
                let m = random_spd(&mut r, n, 0.5);
                let (want_q, want_diag, want_off) = SymmetricTridiagonal::new(m.clone()).unpack();
                let mut a = m.clone();
                let off = tridiagonalize(isa, a.as_mut_slice(), n);
                let mut q = DMatrix::identity(n, n);
                assemble_q(isa, q.as_mut_slice(), a.as_slice(), &off, n);
                let diag: Vec<f64> = (0..n).map(|i| a[(i, i)]).collect();
                let off: Vec<f64> = off.iter().map(|v| v.abs()).collect();
                assert_eq!(
                    bits(&diag),
                    bits(want_diag.as_slice()),
                    "n = {n} on {isa:?}: diagonal"
                );
                assert_eq!(
                    bits(&off),
                    bits(want_off.as_slice()),
                    "n = {n} on {isa:?}: off-diagonal"
                );
                assert_eq!(
                    bits(q.as_slice()),
                    bits(want_q.as_slice()),
                    "n = {n} on {isa:?}: Q"
                );
            }
        }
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
    fn non_finite_entries_end_without_a_panic_or_a_hang() {
        for isa in isas() {
            for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
                for n in [1, 2, 3, 7, 40] {
                    let mut m = DMatrix::identity(n, n);
                    m[(n - 1, 0)] = bad;
                    let (values, vectors) = symmetric_eigen(isa, m.clone());
                    assert_eq!((values.len(), vectors.shape()), (n, (n, n)));
                    let all = DMatrix::from_element(n, n, bad);
                    let (values, _) = symmetric_eigen(isa, all);
                    assert_eq!(values.len(), n);
                }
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
