//! The Echo State Network (SPEC §8).
//!
//! `x(0) = 0`; `x(t) = tanh(W_in s(t) + W x(t-1))`; `o(t) = tanh(W_out x(t))`
//! (plus, with direct links, `W_d s(t) + b` inside the output `tanh`).
//!
//! **Reservoir** ([`Reservoir::generate`]): `W` is `N x N`, each entry non-zero
//! with probability `ρ`, value `±a` with equal probability, `a` set so that
//! the spectral radius of `W` (in `f64`, computed with nalgebra's real Schur
//! decomposition) is `α`. `W_in` is `N x 8`, dense, uniform in `[-1, 1)`
//! times the input scaling. Both are drawn once per run by the master.
//!
//! **Genome** (`2N` reals, `2N + 18` with direct links):
//!
//! | slice               | meaning                                             |
//! |---------------------|-----------------------------------------------------|
//! | `[0, 2N)`           | `W_out`, row-major `2 x N`: `W_out[o][j]` at `N·o + j` |
//! | `[2N, 2N + 16)`     | direct links `W_d`, row-major `2 x 8`: `W_d[o][k]` at `2N + 8o + k` |
//! | `[2N + 16, 2N + 18)`| output biases `b[o]` (left, right)                  |
//!
//! **Arithmetic** (all `f32`, each `*` and `+` rounded separately, no FMA; the
//! order a lane version running `K` epochs side by side must keep per lane):
//! - reservoir unit `i`: `acc = 0`; `acc += W_in[i][k]·s[k]` for `k = 0..8`;
//!   then `acc += W[i][j]·x(t-1)[j]` over the non-zeros of row `i` in
//!   ascending column `j`; `x(t)[i] = tanh(acc)` ([`super::tanh::tanh`]);
//! - output `o`: eight partial sums `p[m] = 0`, `p[m] += W_out[o][j]·x(t)[j]`
//!   for `j ≡ m (mod 8)` in ascending `j`; then
//!   `acc = ((p0 + p1) + (p2 + p3)) + ((p4 + p5) + (p6 + p7))`; with direct
//!   links, then `acc += W_d[o][k]·s[k]` for `k = 0..8` and `acc += b[o]`;
//!   `wheel[o] = tanh(acc)`. (Eight partial sums let the readout use 8-wide
//!   SIMD within one controller instead of one long dependency chain.)
//!
//! The hot path stores `W` in sliced ELL (8 units a slice, each unit's
//! non-zeros in ascending column order, padded with `0·x[N]` terms, `x[N] =
//! 0`, which change no bit) with the `f32` rounding of the canonical `f64`
//! values, and `W_in` column-major (`8 x N`,
//! so that the input term is 8 vectorised passes over the units, each unit
//! still summing in ascending `k`). A lane version keeps these layouts and
//! makes the state `[N][K]`, so each non-zero is one broadcast multiply-add
//! over `K` lanes.

use nalgebra::DMatrix;
use rand::RngCore;
use serde::{Deserialize, Serialize};

use super::tanh::{tanh, tanh_in_place};
use super::{dense_f32, Controller, ControllerError, ControllerSpecError, N_SENSORS, N_WHEELS};
use crate::seeds::{rng_from_seed, unit_f64};

/// Largest accepted reservoir size `N`.
pub const MAX_RESERVOIR: usize = 1000;
/// Reservoir draws tried before [`ControllerError::DegenerateReservoir`].
pub const MAX_DRAWS: u32 = 64;
/// Genes added by direct links: `W_d` (2 x 8) and 2 biases.
pub const DIRECT_LINK_GENES: usize = N_WHEELS * N_SENSORS + N_WHEELS;

/// ESN architecture.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EsnSpec {
    /// Reservoir size `N` (paper: 100; also 50 and 200).
    pub n: usize,
    /// Connectivity `ρ` in (0, 1]: probability that an entry of `W` is non-zero.
    pub rho: f64,
    /// Spectral radius `α` of `W` (paper: 0.9).
    pub alpha: f64,
    /// Scale of `W_in`, whose entries are uniform in `[-1, 1]` times this.
    pub input_scaling: f64,
    /// Add direct input->output weights and output biases (+18 genes).
    pub direct_links: bool,
}

impl Default for EsnSpec {
    fn default() -> Self {
        Self {
            n: 100,
            rho: 0.1,
            alpha: 0.9,
            input_scaling: 1.0,
            direct_links: false,
        }
    }
}

impl EsnSpec {
    /// `2N`, plus 18 with direct links.
    pub fn genome_len(&self) -> usize {
        N_WHEELS * self.n
            + if self.direct_links {
                DIRECT_LINK_GENES
            } else {
                0
            }
    }

    /// `n` in `1..=MAX_RESERVOIR`, `rho` in (0, 1], `alpha` finite and
    /// positive, `input_scaling` finite and non-negative.
    pub fn validate(&self) -> Result<(), ControllerSpecError> {
        if self.n == 0 || self.n > MAX_RESERVOIR {
            return Err(ControllerSpecError::new(
                "n",
                format!("must be in 1..={MAX_RESERVOIR}, got {}", self.n),
            ));
        }
        if !(self.rho > 0.0 && self.rho <= 1.0) {
            return Err(ControllerSpecError::new(
                "rho",
                format!("must be in (0, 1], got {}", self.rho),
            ));
        }
        if !(self.alpha.is_finite() && self.alpha > 0.0) {
            return Err(ControllerSpecError::new(
                "alpha",
                format!("must be finite and > 0, got {}", self.alpha),
            ));
        }
        if !(self.input_scaling.is_finite() && self.input_scaling >= 0.0) {
            return Err(ControllerSpecError::new(
                "input_scaling",
                format!("must be finite and >= 0, got {}", self.input_scaling),
            ));
        }
        Ok(())
    }
}

/// The fixed part of an ESN, drawn once per run by the master.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Reservoir {
    /// Reservoir size `N`.
    pub n: usize,
    /// Non-zero entries of `W` as (row, column, value), sorted by row then
    /// column. Canonical values are `f64` (the spectral radius holds for
    /// them); the hot path computes with their `f32` rounding.
    pub w: Vec<(u32, u32, f64)>,
    /// `W_in`, row-major N x 8.
    pub w_in: Vec<f64>,
}

impl Reservoir {
    /// Draw `W` and `W_in` from `seed`.
    ///
    /// Rule: draw `d = 0, 1, ..` uses [`crate::seeds::rng_from_seed`]`(seed)`
    /// on ChaCha stream `d`. In it, for each row `i` then column `j`, a
    /// uniform `u` ([`crate::seeds::unit_f64`]) makes the entry non-zero when
    /// `u < ρ`, and then the top bit of one `u64` gives its sign (1: `+`);
    /// after `W`, `W_in[i][k]` (row-major) is `(2u - 1) · input_scaling`. The sign matrix `S` must have a non-zero
    /// spectral radius: a draw whose support has no cycle (so `S` is
    /// nilpotent) or whose computed radius is below 1/2 is discarded and
    /// the next stream drawn. (A non-nilpotent integer matrix has spectral
    /// radius at least 1: its non-zero eigenvalues are the roots of a monic
    /// integer polynomial with a non-zero constant term.) Then
    /// `a = α / ρ(S)` and `W = a·S`. After [`MAX_DRAWS`] discarded draws the
    /// error is [`ControllerError::DegenerateReservoir`].
    pub fn generate(spec: &EsnSpec, seed: u64) -> Result<Reservoir, ControllerError> {
        spec.validate()?;
        let n = spec.n;
        for draw in 0..MAX_DRAWS {
            let mut rng = rng_from_seed(seed);
            rng.set_stream(u64::from(draw));
            let mut signs: Vec<(u32, u32, f64)> = Vec::new();
            for i in 0..n {
                for j in 0..n {
                    if unit_f64(&mut rng) < spec.rho {
                        let s = if rng.next_u64() >> 63 == 1 { 1.0 } else { -1.0 };
                        signs.push((i as u32, j as u32, s));
                    }
                }
            }
            let w_in: Vec<f64> = (0..n * N_SENSORS)
                .map(|_| (2.0 * unit_f64(&mut rng) - 1.0) * spec.input_scaling)
                .collect();
            if is_acyclic(n, &signs) {
                continue;
            }
            let radius = spectral_radius(n, &signs)?;
            if radius < 0.5 {
                continue;
            }
            let a = spec.alpha / radius;
            let w = signs.into_iter().map(|(i, j, s)| (i, j, s * a)).collect();
            return Ok(Reservoir { n, w, w_in });
        }
        Err(ControllerError::DegenerateReservoir {
            n,
            rho: spec.rho,
            attempts: MAX_DRAWS,
        })
    }

    /// The spectral radius of `W` (its `f64` values), by nalgebra's Schur
    /// decomposition.
    pub fn spectral_radius(&self) -> Result<f64, ControllerError> {
        spectral_radius(self.n, &self.w)
    }

    /// Worker-side check against the spec: `n` equal to `spec.n` and within
    /// [`MAX_RESERVOIR`], `W_in` of `8N` values, at most `N²` entries of `W`
    /// with indices below `N`, strictly sorted by (row, column), every value
    /// finite and within the `f32` range.
    pub fn validate(&self, spec: &EsnSpec) -> Result<(), ControllerError> {
        let bad = |field: &str, message: String| ControllerError::InvalidContext {
            field: format!("reservoir.{field}"),
            message,
        };
        let n = self.n;
        if n != spec.n {
            return Err(bad("n", format!("is {n}, controller.n is {}", spec.n)));
        }
        if n == 0 || n > MAX_RESERVOIR {
            return Err(bad("n", format!("must be in 1..={MAX_RESERVOIR}, got {n}")));
        }
        if self.w_in.len() != n * N_SENSORS {
            return Err(bad(
                "w_in",
                format!(
                    "has {} values, needs N x 8 = {}",
                    self.w_in.len(),
                    n * N_SENSORS
                ),
            ));
        }
        let fits = |v: f64| v.is_finite() && v.abs() <= f32::MAX as f64;
        if let Some((k, v)) = self.w_in.iter().enumerate().find(|(_, v)| !fits(**v)) {
            return Err(bad(
                "w_in",
                format!("value {k} ({v}) is not a finite f32-range number"),
            ));
        }
        if self.w.len() > n * n {
            return Err(bad(
                "w",
                format!("has {} entries, more than N² = {}", self.w.len(), n * n),
            ));
        }
        let mut prev: Option<(u32, u32)> = None;
        for (k, &(i, j, v)) in self.w.iter().enumerate() {
            if i as usize >= n || j as usize >= n {
                return Err(bad(
                    "w",
                    format!("entry {k} at ({i}, {j}) is outside the {n} x {n} matrix"),
                ));
            }
            if prev.is_some_and(|p| p >= (i, j)) {
                return Err(bad(
                    "w",
                    format!("entry {k} at ({i}, {j}) is not after the previous one in (row, column) order (duplicate or unsorted)"),
                ));
            }
            if !fits(v) {
                return Err(bad(
                    "w",
                    format!("entry {k} at ({i}, {j}) has value {v}, not a finite f32-range number"),
                ));
            }
            prev = Some((i, j));
        }
        Ok(())
    }
}

/// `true` if the directed graph `i -> j` over the entries has no cycle
/// (self-loops are cycles), i.e. every matrix with that support is nilpotent.
fn is_acyclic(n: usize, entries: &[(u32, u32, f64)]) -> bool {
    let mut indegree = vec![0usize; n];
    let mut out: Vec<Vec<u32>> = vec![Vec::new(); n];
    for &(i, j, _) in entries {
        out[i as usize].push(j);
        indegree[j as usize] += 1;
    }
    let mut ready: Vec<usize> = (0..n).filter(|&v| indegree[v] == 0).collect();
    let mut seen = 0;
    while let Some(v) = ready.pop() {
        seen += 1;
        for &j in &out[v] {
            indegree[j as usize] -= 1;
            if indegree[j as usize] == 0 {
                ready.push(j as usize);
            }
        }
    }
    seen == n
}

/// Largest eigenvalue modulus of the sparse `n x n` matrix, by the real
/// Schur form (complex pairs included). The modulus is `libm::hypot`, not
/// `Complex::norm` (the C library's `hypot`, whose result differs between C
/// libraries and glibc versions): every `W` weight is scaled by it.
fn spectral_radius(n: usize, entries: &[(u32, u32, f64)]) -> Result<f64, ControllerError> {
    if entries.is_empty() {
        return Ok(0.0);
    }
    let mut m = DMatrix::<f64>::zeros(n, n);
    for &(i, j, v) in entries {
        m[(i as usize, j as usize)] = v;
    }
    let schur = nalgebra::linalg::Schur::try_new(m, f64::EPSILON, 100 * n + 100)
        .ok_or(ControllerError::EigenSolver { n })?;
    Ok(schur
        .complex_eigenvalues()
        .iter()
        .map(|z| libm::hypot(z.re, z.im))
        .fold(0.0, f64::max))
}

/// Rows of `W` per slice of the sliced-ELL layout.
const SLICE: usize = 8;

/// A built ESN controller: the reservoir in `f32` sliced ELL, the readout,
/// the state.
#[derive(Debug, Clone, PartialEq)]
pub struct Esn {
    n: usize,
    /// Non-zeros of `W`.
    nnz: usize,
    /// Sliced ELL of `W`: slice `s` (units `8s..8s + 8`) has `len_s =
    /// (slice_ptr[s + 1] - slice_ptr[s]) / 8` columns; entry `(c, r)` (the
    /// `c`-th non-zero of unit `8s + r`, in ascending column order) is at
    /// `slice_ptr[s] + 8c + r` in `cols`/`vals`. Shorter rows are padded
    /// with `(column N, value 0)`, and `x[N]` is always 0.
    slice_ptr: Vec<u32>,
    cols: Vec<u32>,
    vals: Vec<f32>,
    /// `W_in`, column-major: `W_in[i][k]` at `N·k + i`.
    w_in_t: Vec<f32>,
    /// `W_out`, row-major `2 x N`.
    w_out: Vec<f32>,
    /// Direct links `W_d` (row-major `2 x 8`) and output biases.
    direct: Option<([f32; N_WHEELS * N_SENSORS], [f32; N_WHEELS])>,
    /// `x(t-1)` before a step, `x(t)` after; `N + 1` entries, the last 0.
    x: Vec<f32>,
    /// Scratch for the next state, one entry per slice row (`8·⌈N/8⌉`).
    next: Vec<f32>,
}

impl Esn {
    /// Build from the run's reservoir and a readout genome (layout in the
    /// module docs), validating the reservoir against `spec`.
    pub fn new(
        spec: &EsnSpec,
        reservoir: &Reservoir,
        genome: &[f64],
    ) -> Result<Self, ControllerError> {
        spec.validate()?;
        reservoir.validate(spec)?;
        let expected = spec.genome_len();
        if genome.len() != expected {
            return Err(ControllerError::WrongLength {
                controller: "esn",
                got: genome.len(),
                expected,
            });
        }
        let g = dense_f32(genome)?;
        let n = spec.n;
        // Sliced ELL from the (row, column)-sorted entries.
        let mut rows: Vec<Vec<(u32, f32)>> = vec![Vec::new(); n];
        for &(i, j, v) in &reservoir.w {
            rows[i as usize].push((j, v as f32));
        }
        let slices = n.div_ceil(SLICE);
        let mut slice_ptr = Vec::with_capacity(slices + 1);
        let (mut cols, mut vals) = (Vec::new(), Vec::new());
        slice_ptr.push(0u32);
        for s in 0..slices {
            let units = s * SLICE..((s + 1) * SLICE).min(n);
            let len = rows[units.clone()].iter().map(Vec::len).max().unwrap_or(0);
            for c in 0..len {
                for r in 0..SLICE {
                    let entry = rows.get(s * SLICE + r).and_then(|row| row.get(c));
                    let (j, v) = entry.copied().unwrap_or((n as u32, 0.0));
                    cols.push(j);
                    vals.push(v);
                }
            }
            slice_ptr.push(cols.len() as u32);
        }
        let mut w_in_t = vec![0.0f32; n * N_SENSORS];
        for (idx, &v) in reservoir.w_in.iter().enumerate() {
            let (i, k) = (idx / N_SENSORS, idx % N_SENSORS);
            w_in_t[n * k + i] = v as f32;
        }
        let w_out = g[..N_WHEELS * n].to_vec();
        let direct = spec.direct_links.then(|| {
            let d = &g[N_WHEELS * n..];
            let mut wd = [0.0f32; N_WHEELS * N_SENSORS];
            wd.copy_from_slice(&d[..N_WHEELS * N_SENSORS]);
            let b = [d[N_WHEELS * N_SENSORS], d[N_WHEELS * N_SENSORS + 1]];
            (wd, b)
        });
        Ok(Self {
            n,
            nnz: reservoir.w.len(),
            slice_ptr,
            cols,
            vals,
            w_in_t,
            w_out,
            direct,
            x: vec![0.0; n + 1],
            next: vec![0.0; slices * SLICE],
        })
    }

    /// Reservoir size `N`.
    pub fn n(&self) -> usize {
        self.n
    }

    /// The current reservoir state `x(t)`.
    pub fn state(&self) -> &[f32] {
        &self.x[..self.n]
    }

    /// Non-zeros of `W`.
    pub fn nonzeros(&self) -> usize {
        self.nnz
    }
}

impl Controller for Esn {
    fn reset(&mut self) {
        self.x.iter_mut().for_each(|v| *v = 0.0);
    }

    fn step(&mut self, sensors: &[f32; N_SENSORS], wheels: &mut [f32; N_WHEELS]) {
        let n = self.n;
        self.next.iter_mut().for_each(|a| *a = 0.0);
        for (k, &s) in sensors.iter().enumerate() {
            for (a, w) in self.next.iter_mut().zip(&self.w_in_t[n * k..n * (k + 1)]) {
                *a += w * s;
            }
        }
        // Eight units at a time, so that eight independent sums are in flight
        // and the loop length changes only once per slice. A padding term
        // adds 0·0 = +0, which leaves the sum bitwise unchanged: a sum that
        // starts at +0 is never -0 under round-to-nearest.
        for (s, out) in self.next.chunks_exact_mut(SLICE).enumerate() {
            let (lo, hi) = (self.slice_ptr[s] as usize, self.slice_ptr[s + 1] as usize);
            let mut acc = [0.0f32; SLICE];
            acc.copy_from_slice(out);
            for (cs, vs) in self.cols[lo..hi]
                .chunks_exact(SLICE)
                .zip(self.vals[lo..hi].chunks_exact(SLICE))
            {
                for r in 0..SLICE {
                    acc[r] += vs[r] * self.x[cs[r] as usize];
                }
            }
            out.copy_from_slice(&acc);
        }
        tanh_in_place(&mut self.next[..n]);
        self.x[..n].copy_from_slice(&self.next[..n]);
        let x = &self.x[..n];
        for (o, (wheel, w_out)) in wheels
            .iter_mut()
            .zip(self.w_out.chunks_exact(n))
            .enumerate()
        {
            let mut acc = readout(w_out, x);
            if let Some((wd, b)) = &self.direct {
                for (w, s) in wd[o * N_SENSORS..(o + 1) * N_SENSORS].iter().zip(sensors) {
                    acc += w * s;
                }
                acc += b[o];
            }
            *wheel = tanh(acc);
        }
    }
}

/// `Σ_j w[j]·x[j]` in the documented order: eight partial sums by `j mod 8`,
/// combined `((p0 + p1) + (p2 + p3)) + ((p4 + p5) + (p6 + p7))`.
#[inline]
pub fn readout(w: &[f32], x: &[f32]) -> f32 {
    let mut p = [0.0f32; 8];
    let (wc, xc) = (w.chunks_exact(8), x.chunks_exact(8));
    let (wr, xr) = (wc.remainder(), xc.remainder());
    for (wc, xc) in wc.zip(xc) {
        for m in 0..8 {
            p[m] += wc[m] * xc[m];
        }
    }
    for (m, (w, x)) in wr.iter().zip(xr).enumerate() {
        p[m] += w * x;
    }
    ((p[0] + p[1]) + (p[2] + p[3])) + ((p[4] + p[5]) + (p[6] + p[7]))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn spec(n: usize) -> EsnSpec {
        EsnSpec {
            n,
            ..EsnSpec::default()
        }
    }

    #[test]
    fn esn_spectral_radius_is_alpha_within_1e9() {
        for (n, seed) in [(50, 1u64), (100, 2), (200, 3)] {
            let r = Reservoir::generate(&spec(n), seed).unwrap();
            let radius = r.spectral_radius().unwrap();
            assert!((radius - 0.9).abs() <= 1e-9, "n = {n}: radius {radius}");
            // Independent cross-check: the growth rate of W^k v (Gelfand).
            let mut v = vec![1.0f64; n];
            let mut log_growth = 0.0;
            let (burn, steps) = (500, 3000);
            for k in 0..burn + steps {
                let mut next = vec![0.0; n];
                for &(i, j, w) in &r.w {
                    next[i as usize] += w * v[j as usize];
                }
                let norm = next.iter().map(|x| x * x).sum::<f64>().sqrt();
                if k >= burn {
                    log_growth += norm.ln();
                }
                v = next.into_iter().map(|x| x / norm).collect();
            }
            let rate = (log_growth / steps as f64).exp();
            assert!(
                (rate - 0.9).abs() < 0.01,
                "n = {n}: power-iteration rate {rate}"
            );
            // Density near rho, signs balanced, one magnitude.
            let density = r.w.len() as f64 / (n * n) as f64;
            assert!((density - 0.1).abs() < 0.03, "density {density}");
            let a = r.w[0].2.abs();
            assert!(r.w.iter().all(|e| e.2.abs() == a));
            assert!(r.w_in.iter().all(|v| (-1.0..1.0).contains(v)));
            assert_eq!(r.validate(&spec(n)), Ok(()));
        }
    }

    #[test]
    fn esn_reservoir_is_a_pure_function_of_the_seed() {
        let a = Reservoir::generate(&spec(50), 7).unwrap();
        assert_eq!(a, Reservoir::generate(&spec(50), 7).unwrap());
        assert_ne!(a, Reservoir::generate(&spec(50), 8).unwrap());
    }

    #[test]
    fn esn_zero_radius_draws_are_redrawn_or_refused() {
        // N = 1, rho = 0.5: the empty draw is discarded, W = [±alpha].
        for seed in 0..20 {
            let s = EsnSpec {
                n: 1,
                rho: 0.5,
                ..EsnSpec::default()
            };
            let r = Reservoir::generate(&s, seed).unwrap();
            assert_eq!(r.w.len(), 1);
            assert!((r.w[0].2.abs() - 0.9).abs() < 1e-15);
        }
        // A nilpotent sign pattern with a cycle is caught by the radius rule.
        let nil = [(0, 0, 1.0), (0, 1, 1.0), (1, 0, -1.0), (1, 1, -1.0)];
        assert!(!is_acyclic(2, &nil));
        assert!(spectral_radius(2, &nil).unwrap() < 0.5);
        // Hopeless connectivity: a clear error.
        let s = EsnSpec {
            n: 2,
            rho: 1e-9,
            ..EsnSpec::default()
        };
        assert_eq!(
            Reservoir::generate(&s, 0),
            Err(ControllerError::DegenerateReservoir {
                n: 2,
                rho: 1e-9,
                attempts: MAX_DRAWS
            })
        );
    }

    #[test]
    fn esn_echo_state_property_forgets_the_initial_state() {
        let s = spec(100);
        let r = Reservoir::generate(&s, 11).unwrap();
        let g: Vec<f64> = (0..200)
            .map(|i| ((i * 37 % 101) as f64 / 50.0) - 1.0)
            .collect();
        let mut a = Esn::new(&s, &r, &g).unwrap();
        let mut b = a.clone();
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        for v in b.x[..100].iter_mut() {
            *v = 2.0 * rng.random::<f32>() - 1.0;
        }
        let dist = |a: &Esn, b: &Esn| {
            a.x.iter()
                .zip(&b.x)
                .map(|(p, q)| (p - q).abs())
                .fold(0.0f32, f32::max)
        };
        assert!(dist(&a, &b) > 0.5);
        let (mut wa, mut wb) = ([0.0; 2], [0.0; 2]);
        for _ in 0..200 {
            let mut sensors = [0.0f32; 8];
            sensors.iter_mut().for_each(|v| *v = rng.random());
            a.step(&sensors, &mut wa);
            b.step(&sensors, &mut wb);
        }
        let d = dist(&a, &b);
        assert!(d < 1e-5, "states still {d} apart after 200 steps");
        assert!((wa[0] - wb[0]).abs() < 1e-5 && (wa[1] - wb[1]).abs() < 1e-5);
    }

    #[test]
    #[allow(clippy::needless_range_loop)] // the reference reads like the docs
    fn esn_step_follows_the_documented_arithmetic() {
        let s = EsnSpec {
            n: 3,
            direct_links: true,
            ..EsnSpec::default()
        };
        let r = Reservoir {
            n: 3,
            w: vec![(0, 1, 0.5), (1, 2, -0.25), (2, 0, 0.75)],
            w_in: (0..24).map(|k| k as f64 / 24.0 - 0.5).collect(),
        };
        let g: Vec<f64> = (0..24).map(|k| (k as f64 - 12.0) / 10.0).collect();
        let mut esn = Esn::new(&s, &r, &g).unwrap();
        let sens: [f32; 8] = [0.1, 0.9, 0.0, 0.3, 0.5, 0.2, 0.7, 1.0];
        let mut wheels = [0.0; 2];
        let mut x = [0.0f32; 3];
        for _ in 0..3 {
            esn.step(&sens, &mut wheels);
            let mut nx = [0.0f32; 3];
            for i in 0..3 {
                let mut acc = 0.0f32;
                for k in 0..8 {
                    acc += r.w_in[8 * i + k] as f32 * sens[k];
                }
                for &(ri, j, v) in &r.w {
                    if ri as usize == i {
                        acc += v as f32 * x[j as usize];
                    }
                }
                nx[i] = tanh(acc);
            }
            x = nx;
            assert_eq!(esn.state(), &x);
            for o in 0..2 {
                // N = 3: partial sums p0..p2 hold one term each.
                let t: Vec<f32> = (0..3).map(|j| g[3 * o + j] as f32 * x[j]).collect();
                let mut acc = (t[0] + t[1]) + t[2];
                for k in 0..8 {
                    acc += g[6 + 8 * o + k] as f32 * sens[k];
                }
                acc += g[22 + o] as f32;
                assert_eq!(wheels[o], tanh(acc));
            }
        }
        esn.reset();
        assert!(esn.state().iter().all(|&v| v == 0.0));
    }

    /// The documented arithmetic, written plainly (row by row, CSR).
    fn reference_step(
        r: &Reservoir,
        g: &[f64],
        direct: bool,
        x: &[f32],
        s: &[f32; 8],
    ) -> (Vec<f32>, [f32; 2]) {
        let n = r.n;
        let mut next = vec![0.0f32; n];
        for (i, a) in next.iter_mut().enumerate() {
            let mut acc = 0.0f32;
            for (k, sk) in s.iter().enumerate() {
                acc += r.w_in[8 * i + k] as f32 * sk;
            }
            for &(_, j, v) in r.w.iter().filter(|e| e.0 as usize == i) {
                acc += v as f32 * x[j as usize];
            }
            *a = tanh(acc);
        }
        let mut wheels = [0.0f32; 2];
        for (o, wheel) in wheels.iter_mut().enumerate() {
            let w: Vec<f32> = g[n * o..n * (o + 1)].iter().map(|&v| v as f32).collect();
            let mut acc = readout(&w, &next);
            if direct {
                for (k, sk) in s.iter().enumerate() {
                    acc += g[2 * n + 8 * o + k] as f32 * sk;
                }
                acc += g[2 * n + 16 + o] as f32;
            }
            *wheel = tanh(acc);
        }
        (next, wheels)
    }

    #[test]
    fn esn_fast_step_is_bitwise_the_documented_arithmetic() {
        for (n, direct) in [(100, false), (37, true), (200, true)] {
            let s = EsnSpec {
                n,
                direct_links: direct,
                ..EsnSpec::default()
            };
            let r = Reservoir::generate(&s, n as u64).unwrap();
            let mut rng = ChaCha8Rng::seed_from_u64(3);
            let g: Vec<f64> = (0..s.genome_len())
                .map(|_| rng.random::<f64>() * 2.0 - 1.0)
                .collect();
            let mut esn = Esn::new(&s, &r, &g).unwrap();
            let mut x = vec![0.0f32; n];
            let mut wheels = [0.0f32; 2];
            for t in 0..60 {
                let sensors: [f32; 8] = std::array::from_fn(|_| rng.random());
                esn.step(&sensors, &mut wheels);
                let (nx, w) = reference_step(&r, &g, direct, &x, &sensors);
                x = nx;
                let bits = |v: &[f32]| v.iter().map(|f| f.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(esn.state()), bits(&x), "n = {n}, step {t}: state");
                assert_eq!(bits(&wheels), bits(&w), "n = {n}, step {t}: wheels");
            }
        }
    }

    #[test]
    fn esn_readout_sums_in_the_documented_order() {
        // 19 terms: p[m] gets j = m, m + 8, m + 16 (the last only for m < 3).
        let w: Vec<f32> = (0..19).map(|j| 1.0 + j as f32 * 1e-3).collect();
        let x: Vec<f32> = (0..19)
            .map(|j| {
                let sign = if j % 3 == 0 { -1.0 } else { 1.0 };
                sign * (1 + j * 7919 % 13) as f32 * 10f32.powi(j % 5)
            })
            .collect();
        let mut p = [0.0f32; 8];
        for j in 0..19 {
            p[j % 8] += w[j] * x[j];
        }
        let want = ((p[0] + p[1]) + (p[2] + p[3])) + ((p[4] + p[5]) + (p[6] + p[7]));
        assert_eq!(readout(&w, &x).to_bits(), want.to_bits());
        let sequential = w.iter().zip(&x).fold(0.0f32, |a, (w, x)| a + w * x);
        assert_ne!(want, sequential, "the test data must tell the orders apart");
    }

    #[test]
    fn esn_bad_reservoirs_and_genomes_are_refused_by_field() {
        let s = spec(4);
        let good = Reservoir {
            n: 4,
            w: vec![(0, 1, 0.5), (2, 3, 0.5)],
            w_in: vec![0.0; 32],
        };
        assert_eq!(good.validate(&s), Ok(()));
        let field = |r: &Reservoir| match r.validate(&s) {
            Err(ControllerError::InvalidContext { field, .. }) => field,
            other => panic!("expected InvalidContext, got {other:?}"),
        };
        let mut r = good.clone();
        r.n = 5;
        assert_eq!(field(&r), "reservoir.n");
        let mut r = good.clone();
        r.w_in.pop();
        assert_eq!(field(&r), "reservoir.w_in");
        let mut r = good.clone();
        r.w_in[3] = f64::NAN;
        assert_eq!(field(&r), "reservoir.w_in");
        let mut r = good.clone();
        r.w[1] = (2, 4, 0.5);
        assert_eq!(field(&r), "reservoir.w");
        let mut r = good.clone();
        r.w[1] = (0, 1, 0.5);
        assert_eq!(field(&r), "reservoir.w");
        let mut r = good.clone();
        r.w.swap(0, 1);
        assert_eq!(field(&r), "reservoir.w");
        let mut r = good.clone();
        r.w[0].2 = 1e40;
        assert_eq!(field(&r), "reservoir.w");
        assert!(matches!(
            Esn::new(&s, &good, &[0.0; 7]),
            Err(ControllerError::WrongLength {
                got: 7,
                expected: 8,
                ..
            })
        ));
        let bad_specs = [
            (
                EsnSpec { n: 0, ..s.clone() },
                "controller.n must be in 1..=1000, got 0",
            ),
            (
                EsnSpec {
                    rho: 0.0,
                    ..s.clone()
                },
                "controller.rho must be in (0, 1], got 0",
            ),
            (
                EsnSpec {
                    rho: f64::NAN,
                    ..s.clone()
                },
                "controller.rho must be in (0, 1], got NaN",
            ),
            (
                EsnSpec {
                    alpha: -1.0,
                    ..s.clone()
                },
                "controller.alpha must be finite and > 0, got -1",
            ),
            (
                EsnSpec {
                    input_scaling: f64::INFINITY,
                    ..s.clone()
                },
                "controller.input_scaling must be finite and >= 0, got inf",
            ),
        ];
        for (spec, msg) in bad_specs {
            assert_eq!(spec.validate().unwrap_err().to_string(), msg);
        }
    }
}
