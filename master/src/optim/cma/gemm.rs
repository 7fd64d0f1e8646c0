//! `C ← β C + A B` in a fixed order of operations: CMA-ES's two matrix
//! products (drawing the samples, the rank-μ update), the same bits on every
//! CPU.
//!
//! nalgebra's `gemm` hands `f64` products to matrixmultiply, which picks a
//! kernel for the CPU at run time (AVX-512, FMA + AVX2, AVX, SSE2), each
//! with its own blocking and, where it can, fused multiply-adds: CMA-ES's
//! numbers, and so a whole run, then depended on the master's CPU (a run
//! resumed from a checkpoint on another machine continued differently).
//! Here every element is `β c_ij + Σ_k a_ik b_kj`, `β c_ij` first and the
//! products added in `k` order, each `*` and `+` rounded separately (Rust
//! never fuses them), or `Σ_k` from `+0` when `β = 0` (then `C`'s old
//! values are ignored, NaN included, as BLAS does). `C` is computed in
//! tiles of 8 rows (16 with AVX-512) by 4 columns kept in registers over the
//! whole `k` loop: per product step, 8 (16) contiguous elements of a column
//! of `A` (nalgebra's storage is column-major) times 4 broadcast elements of
//! `B` (copied once per panel of 4 columns into rows of 4, read in order),
//! which the compiler vectorises without changing any element's arithmetic
//! (each element still adds its own products one by one in `k` order;
//! tested bitwise against that sum written out); rows left over take tiles
//! of 8, 4 and 2 rows and then one. It is compiled for AVX-512F, AVX2 and
//! the baseline and picked at run time, like the simulation's lanes, with
//! the same results on all three (tested). `cargo bench -p master --bench
//! cma -- gemm` times it against nalgebra's at CMA-ES's shapes.

use common::lockstep::Isa;
use nalgebra::DMatrix;

/// Column-major operands: element `(i, j)` of a matrix with leading
/// dimension `ld` is `data[i + j * ld]`.
#[derive(Clone, Copy)]
pub struct Cm<'a> {
    pub data: &'a [f64],
    pub ld: usize,
}

/// `C[..m, ..n] ← β C + A[..m, ..k] B[..k, ..n]` on column-major slices,
/// for the instruction set `isa` (results do not depend on it).
#[allow(clippy::too_many_arguments)]
pub fn gemm(
    isa: Isa,
    (m, n, k): (usize, usize, usize),
    beta: f64,
    c: &mut [f64],
    ldc: usize,
    a: Cm<'_>,
    b: Cm<'_>,
) {
    if m == 0 || n == 0 {
        return;
    }
    // Every column touched lies inside its slice (panics name a caller's
    // bug; CMA-ES's shapes are fixed at construction).
    assert!(
        ldc >= m && a.ld >= m && b.ld >= k,
        "gemm: leading dimensions"
    );
    assert!(c.len() >= (n - 1) * ldc + m, "gemm: C too short");
    assert!(
        k == 0 || a.data.len() >= (k - 1) * a.ld + m,
        "gemm: A too short"
    );
    assert!(
        k == 0 || b.data.len() >= (n - 1) * b.ld + k,
        "gemm: B too short"
    );
    /// Tiles of `MR × NR` elements of `C` held in registers over the whole
    /// `k` loop (one load and store of `C` per tile instead of one per
    /// product); each element's sum is the same sequence whatever the tile.
    #[inline(always)]
    fn body<const MR: usize, const NR: usize>(
        (m, n, k): (usize, usize, usize),
        beta: f64,
        c: &mut [f64],
        ldc: usize,
        a: Cm,
        b: Cm,
    ) {
        let nt = n - n % NR;
        if nt > 0 {
            // One buffer for every panel's packed `B` (see `panel`).
            let mut packed = vec![[0.0f64; NR]; k];
            for j0 in (0..nt).step_by(NR) {
                panel::<MR, NR>((m, k), j0, beta, c, ldc, a, b, &mut packed);
            }
        }
        // The last columns as one narrower panel (CMA-ES's λ = 19 at
        // n = 200 leaves three).
        const { assert!(NR == 4, "the leftover panels below are for NR = 4") };
        let d = (m, k);
        match n - nt {
            0 => {}
            1 => panel::<MR, 1>(d, nt, beta, c, ldc, a, b, &mut vec![[0.0; 1]; k]),
            2 => panel::<MR, 2>(d, nt, beta, c, ldc, a, b, &mut vec![[0.0; 2]; k]),
            _ => panel::<MR, 3>(d, nt, beta, c, ldc, a, b, &mut vec![[0.0; 3]; k]),
        }
    }
    /// The tile for the instruction set: 16 × 4 with AVX-512 (eight
    /// registers of sums, enough independent additions to hide their
    /// latency), 8 × 4 otherwise (eight AVX2 registers).
    #[inline(always)]
    fn tiled(
        wide: bool,
        d: (usize, usize, usize),
        beta: f64,
        c: &mut [f64],
        ldc: usize,
        a: Cm,
        b: Cm,
    ) {
        if wide {
            body::<16, 4>(d, beta, c, ldc, a, b)
        } else {
            body::<8, 4>(d, beta, c, ldc, a, b)
        }
    }
    let d = (m, n, k);
    let wide = isa == Isa::Avx512;
    common::isa_call!(isa, tiled(
        wide: bool,
        d: (usize, usize, usize),
        beta: f64,
        c: &mut [f64],
        ldc: usize,
        a: Cm,
        b: Cm,
    ) -> ())
}

/// Columns `j0..j0 + N` of `C`, all `m` rows: `MR`-row tiles, then the
/// remaining rows in tiles of 8, 4 and 2 rows (each still a vector
/// operation per product step), and a last row alone. `B`'s `k × N` block
/// is first copied into `packed` row by row (`packed[p][jj] = B[p, j0 +
/// jj]`), which every tile of the panel then reads in order: no bounds
/// checks or scattered column pointers in the product loop.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn panel<const MR: usize, const N: usize>(
    (m, k): (usize, usize),
    j0: usize,
    beta: f64,
    c: &mut [f64],
    ldc: usize,
    a: Cm<'_>,
    b: Cm<'_>,
    packed: &mut [[f64; N]],
) {
    let packed = &mut packed[..k];
    for (p, row) in packed.iter_mut().enumerate() {
        for (jj, v) in row.iter_mut().enumerate() {
            *v = b.data[p + (j0 + jj) * b.ld];
        }
    }
    let packed = &*packed;
    let mt = m - m % MR;
    for i0 in (0..mt).step_by(MR) {
        tile::<MR, N>((i0, j0), beta, c, ldc, a, packed);
    }
    let mut i0 = mt;
    if MR > 8 && m - i0 >= 8 {
        tile::<8, N>((i0, j0), beta, c, ldc, a, packed);
        i0 += 8;
    }
    if MR > 4 && m - i0 >= 4 {
        tile::<4, N>((i0, j0), beta, c, ldc, a, packed);
        i0 += 4;
    }
    if MR > 2 && m - i0 >= 2 {
        tile::<2, N>((i0, j0), beta, c, ldc, a, packed);
        i0 += 2;
    }
    if i0 < m {
        tile::<1, N>((i0, j0), beta, c, ldc, a, packed);
    }
}

/// `C[i0.., j0..]` (an `R × N` block) `← β C + A[i0.., ..k] B[..k, j0..]`,
/// with `B`'s block packed by rows (`packed`, `k` of them), each element
/// `β c` (or `+0` when `β = 0`) plus its products in `k` order, the block
/// in registers throughout. The caller keeps the block inside the shapes
/// `gemm` checked.
#[inline(always)]
fn tile<const R: usize, const N: usize>(
    (i0, j0): (usize, usize),
    beta: f64,
    c: &mut [f64],
    ldc: usize,
    a: Cm<'_>,
    packed: &[[f64; N]],
) {
    let mut acc = [[0.0f64; R]; N];
    if beta != 0.0 {
        for (jj, col) in acc.iter_mut().enumerate() {
            let cj = &c[i0 + (j0 + jj) * ldc..][..R];
            for (v, &old) in col.iter_mut().zip(cj) {
                *v = old * beta;
            }
        }
    }
    // Column `p` of `A` from row `i0` on, for `p` in `0..k` (`packed`'s
    // length): `A`'s slice holds `(k - 1) ld + m` elements (checked; none
    // when `k = 0`).
    let a_from = a.data.get(i0..).unwrap_or(&[]);
    for (a_col, bp) in a_from.chunks(a.ld).zip(packed) {
        let ap: &[f64; R] = a_col[..R].try_into().expect("R rows");
        for (jj, col) in acc.iter_mut().enumerate() {
            let bpj = bp[jj];
            for (v, &ai) in col.iter_mut().zip(ap) {
                *v += ai * bpj;
            }
        }
    }
    for (jj, col) in acc.iter().enumerate() {
        c[i0 + (j0 + jj) * ldc..][..R].copy_from_slice(col);
    }
}

/// `C ← β C + A B` on whole matrices.
pub fn gemm_mat(isa: Isa, beta: f64, c: &mut DMatrix<f64>, a: &DMatrix<f64>, b: &DMatrix<f64>) {
    assert!(
        a.nrows() == c.nrows() && b.ncols() == c.ncols() && a.ncols() == b.nrows(),
        "gemm: shapes"
    );
    let (m, n, k) = (c.nrows(), c.ncols(), a.ncols());
    let a = Cm {
        data: a.as_slice(),
        ld: a.nrows().max(1),
    };
    let b = Cm {
        data: b.as_slice(),
        ld: b.nrows(),
    };
    let ldc = c.nrows().max(1);
    gemm(isa, (m, n, k), beta, c.as_mut_slice(), ldc, a, b);
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn random(r: &mut rand_chacha::ChaCha8Rng, m: usize, n: usize) -> DMatrix<f64> {
        DMatrix::from_fn(m, n, |_, _| r.random_range(-1.0..1.0))
    }

    #[test]
    fn gemm_matches_nalgebra_and_is_bitwise_the_same_on_every_isa() {
        let mut r = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        for &(m, n, k) in &[(1, 1, 1), (7, 3, 5), (200, 19, 200), (33, 17, 9), (5, 4, 0)] {
            let a = random(&mut r, m, k);
            let b = random(&mut r, k, n);
            let c0 = random(&mut r, m, n);
            for beta in [0.0, 0.7, 1.0] {
                let mut want = c0.clone();
                want.gemm(1.0, &a, &b, beta);
                let mut first: Option<DMatrix<f64>> = None;
                for isa in Isa::available() {
                    let mut c = c0.clone();
                    gemm_mat(isa, beta, &mut c, &a, &b);
                    let err = (&c - &want).abs().max();
                    assert!(err <= 1e-12 * (k as f64 + 1.0), "{m}x{n}x{k}: {err}");
                    match &first {
                        None => first = Some(c),
                        Some(f) => assert!(
                            f.iter()
                                .zip(c.iter())
                                .all(|(x, y)| x.to_bits() == y.to_bits()),
                            "{isa:?} differs from the baseline"
                        ),
                    }
                }
            }
        }
    }

    /// Element `(i, j)` as the module documents it, written out.
    fn documented(
        beta: f64,
        c: f64,
        a: &DMatrix<f64>,
        b: &DMatrix<f64>,
        i: usize,
        j: usize,
    ) -> f64 {
        let mut v = if beta == 0.0 { 0.0 } else { c * beta };
        for p in 0..a.ncols() {
            v += a[(i, p)] * b[(p, j)];
        }
        v
    }

    #[test]
    fn gemm_is_bitwise_the_documented_sum_on_tiles_and_edges() {
        // Shapes with full tiles, partial ones in rows and columns, and
        // fewer rows or columns than a tile; row remainders that take every
        // narrower tile (31 = 16 + 8 + 4 + 2 + 1, and 3 × 8 + 4 + 2 + 1 for
        // AVX2's 8-row tiles; 30; 13 = 8 + 4 + 1); C starts with a NaN,
        // which `β = 0` must ignore.
        let mut r = rand_chacha::ChaCha8Rng::seed_from_u64(6);
        for &(m, n, k) in &[
            (200, 19, 200),
            (16, 8, 3),
            (9, 5, 7),
            (3, 2, 4),
            (8, 4, 1),
            (31, 6, 5),
            (30, 4, 2),
            (13, 9, 11),
        ] {
            let a = random(&mut r, m, k);
            let b = random(&mut r, k, n);
            let mut c0 = random(&mut r, m, n);
            c0[(m - 1, n - 1)] = f64::NAN;
            for beta in [0.0, 0.7] {
                for isa in Isa::available() {
                    let mut c = c0.clone();
                    gemm_mat(isa, beta, &mut c, &a, &b);
                    for j in 0..n {
                        for i in 0..m {
                            let want = documented(beta, c0[(i, j)], &a, &b, i, j);
                            assert_eq!(
                                c[(i, j)].to_bits(),
                                want.to_bits(),
                                "{isa:?} {m}x{n}x{k} beta {beta}: element ({i}, {j})"
                            );
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn gemm_sums_in_k_order_with_separate_roundings() {
        // One element by hand: β c + a0 b0 + a1 b1 + a2 b2, left to right.
        let a = DMatrix::from_row_slice(1, 3, &[1e16, 1.0, -1e16]);
        let b = DMatrix::from_column_slice(3, 1, &[1.0, 1.0, 1.0]);
        let mut c = DMatrix::from_element(1, 1, 3.0);
        gemm_mat(Isa::detect(), 0.5, &mut c, &a, &b);
        let want = ((0.5f64 * 3.0 + 1e16) + 1.0) + -1e16;
        assert_eq!(c[(0, 0)].to_bits(), want.to_bits());
        // β = 0 ignores C's old values, NaN included.
        let mut c = DMatrix::from_element(1, 1, f64::NAN);
        gemm_mat(Isa::detect(), 0.0, &mut c, &a, &b);
        assert_eq!(c[(0, 0)], ((0.0 + 1e16) + 1.0) + -1e16);
    }

    #[test]
    fn gemm_on_views_updates_only_the_block() {
        // The rank-μ update's use: a block of C with A's rows and B's
        // columns offset, as in `CmaEs::tell`.
        let mut r = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let (n, l, j0, width) = (40, 6, 12, 10);
        let a = random(&mut r, n, l);
        let bt = random(&mut r, l, n);
        let c0 = random(&mut r, n, n);
        let mut want = c0.clone();
        want.view_mut((j0, j0), (n - j0, width)).gemm(
            1.0,
            &a.rows(j0, n - j0),
            &bt.columns(j0, width),
            0.9,
        );
        let mut c = c0.clone();
        gemm(
            Isa::detect(),
            (n - j0, width, l),
            0.9,
            &mut c.as_mut_slice()[j0 + j0 * n..],
            n,
            Cm {
                data: &a.as_slice()[j0..],
                ld: n,
            },
            Cm {
                data: &bt.as_slice()[j0 * l..],
                ld: l,
            },
        );
        for j in 0..n {
            for i in 0..n {
                let inside = (j0..j0 + width).contains(&j) && i >= j0;
                if inside {
                    assert!((c[(i, j)] - want[(i, j)]).abs() < 1e-12);
                } else {
                    assert_eq!(c[(i, j)].to_bits(), c0[(i, j)].to_bits());
                }
            }
        }
    }
}
