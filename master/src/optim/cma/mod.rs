//! `(μ/μ_w, λ)`-CMA-ES with an ask/tell interface, held to pycma.
//!
//! The algorithm is that of Hansen's tutorial, *The CMA Evolution Strategy:
//! A Tutorial* (arXiv:1604.00772), with the active (negative-weight)
//! covariance update of Jastrebski and Arnold (CEC 2006) in the form pycma
//! uses by default, and its strategy parameters as pycma 4.x computes them
//! (see [`params`]). The eigendecomposition of `C` (nalgebra's algorithm, bit for
//! bit, compiled for the CPU: see [`eigen`]) is lazy: it is
//! refreshed when `eigen_gap_factor / (c_1 + c_μ) / n / 10` generations of
//! updates have accumulated, pycma's rule scaled by an option (default 20,
//! see [`CmaOptions::eigen_gap_factor`]; 1 is pycma's rate).
//!
//! Ranking: candidates are sorted by `(fitness, tie_break)`, then by their
//! position in the generation. Only the ranking and the told values enter the
//! update and the stop tests: there is no flat-fitness rule of any kind (no
//! step-size increase on ties, no `tolflatfitness`), so the Vickrey transform
//! (`crate::optim::vickrey`) changes nothing but the ranking.
//!
//! The whole state, the ChaCha8 generator included, is serde: a run saved
//! and restored at any point (between `ask` and `tell` too) continues with
//! the identical sequence of candidates.
//!
//! ```
//! use master::optim::cma::CmaOptions;
//! use master::optim::{Optimizer, Scored};
//! use common::Genome;
//!
//! let mut es = CmaOptions::new(vec![1.0; 4], 0.5).seed(7).build().unwrap();
//! for _ in 0..200 {
//!     let cands = es.ask().unwrap();
//!     let scored: Vec<Scored> = cands
//!         .iter()
//!         .enumerate()
//!         .map(|(k, c)| {
//!             let Genome::Dense(x) = &c.genome else { unreachable!() };
//!             Scored { id: c.id, fitness: x.iter().map(|v| v * v).sum(), tie_break: k as u64 }
//!         })
//!         .collect();
//!     es.tell(&scored).unwrap();
//! }
//! assert!(es.best().unwrap().0 < 1e-10);
//! ```

pub mod eigen;
pub mod gemm;
pub mod options;
pub mod params;
pub mod restart;

use std::collections::VecDeque;

use common::lockstep::Isa;
use common::math;
use common::normal::StandardNormal;
use nalgebra::{DMatrix, DVector};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

pub use options::{default_population_size, CmaOptions, CovarianceMode};
pub use params::StrategyParams;
pub use restart::{RestartOptions, RestartStrategy, Restarts};

use crate::optim::{Candidate, CandidateId, OptimError, Optimizer, Scored, StopReason};

/// The covariance and its factorisation.
#[derive(Debug, Clone, Serialize, Deserialize)]
enum Covariance {
    Full {
        /// `C`; only its lower triangle is maintained between decompositions.
        c: DMatrix<f64>,
        /// Eigenvectors of `C` at the last decomposition (columns).
        b: DMatrix<f64>,
        /// Square roots of the eigenvalues at the last decomposition.
        d: DVector<f64>,
        /// Number of updates of `C` so far.
        updates: u64,
        /// Value of `updates` at the last decomposition.
        decomposed_at: u64,
        /// Decompositions done.
        decompositions: u64,
    },
    Separable {
        /// The diagonal of `C`.
        c: DVector<f64>,
        /// `√c`.
        d: DVector<f64>,
    },
}

/// The best candidate told so far (by told fitness).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Best {
    fitness: f64,
    x: Vec<f64>,
    /// Evaluations told when it was found (end of its generation).
    evaluations: u64,
}

/// Scratch buffers: never serialised, rebuilt on demand.
#[derive(Debug, Clone, Default)]
struct Work {
    order: Vec<(f64, u64, usize)>,
    seen: Vec<bool>,
    /// `D z` (n × λ), then reused for the weighted `y` columns.
    scaled: DMatrix<f64>,
    /// `y` of the ranked candidates, transposed (λ × n).
    y_sel_t: DMatrix<f64>,
    yw: DVector<f64>,
    zw: DVector<f64>,
    bz: DVector<f64>,
}

/// One CMA-ES run: create with [`CmaOptions::build`].
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct CmaEs {
    opts: CmaOptions,
    params: StrategyParams,
    /// Generations of updates between eigendecompositions.
    eigen_gap: f64,
    max_generations: u64,
    tol_stagnation: u64,
    mean: DVector<f64>,
    sigma: f64,
    ps: DVector<f64>,
    pc: DVector<f64>,
    cov: Covariance,
    rng: ChaCha8Rng,
    generation: u64,
    evaluations: u64,
    next_id: u64,
    /// First candidate id of the generation asked and not yet told.
    pending: Option<u64>,
    /// Standard normal draws of the current generation (n × λ, column k =
    /// candidate k).
    z: DMatrix<f64>,
    /// `y = B D z` (or `√c ∘ z`), so that candidate k is `m + σ y_k`.
    y: DMatrix<f64>,
    /// Best told fitness of the last generations, newest first (`tolfun`).
    hist: VecDeque<f64>,
    /// Best and median told fitness of every fifth generation, oldest first
    /// (`tolstagnation`).
    hist_best: Vec<f64>,
    hist_median: Vec<f64>,
    /// Told fitness range of the last generation.
    last_range: f64,
    best: Option<Best>,
    stop: Option<StopReason>,
    #[serde(skip)]
    work: Work,
}

const HIST_LONG_CAP: usize = 20_000;

impl CmaEs {
    /// Start from options: `CmaOptions::new(x0, sigma0)` and its setters.
    pub fn builder(x0: Vec<f64>, sigma0: f64) -> CmaOptions {
        CmaOptions::new(x0, sigma0)
    }

    pub(crate) fn from_valid_options(opts: CmaOptions) -> Self {
        let n = opts.dimension();
        let lambda = opts.effective_population_size();
        let separable = opts.covariance == CovarianceMode::Separable;
        let params = StrategyParams::new(n, lambda, separable, opts.active);
        let eigen_gap = params.pycma_eigen_gap() * opts.eigen_gap_factor;
        let nf = n as f64;
        let lf = lambda as f64;
        let max_generations = opts
            .max_generations
            .unwrap_or((100.0 + 150.0 * (nf + 3.0).powi(2) / lf.sqrt()).floor() as u64);
        let tol_stagnation = opts
            .tol_stagnation
            .unwrap_or((100.0 + 100.0 * math::powf(nf, 1.5) / lf).floor() as u64);
        let cov = if separable {
            Covariance::Separable {
                c: DVector::from_element(n, 1.0),
                d: DVector::from_element(n, 1.0),
            }
        } else {
            Covariance::Full {
                c: DMatrix::identity(n, n),
                b: DMatrix::identity(n, n),
                d: DVector::from_element(n, 1.0),
                updates: 0,
                decomposed_at: 0,
                decompositions: 0,
            }
        };
        CmaEs {
            mean: DVector::from_column_slice(&opts.x0),
            sigma: opts.sigma0,
            ps: DVector::zeros(n),
            pc: DVector::zeros(n),
            cov,
            rng: ChaCha8Rng::seed_from_u64(opts.seed),
            generation: 0,
            evaluations: 0,
            next_id: opts.first_candidate_id,
            pending: None,
            z: DMatrix::zeros(n, lambda),
            y: DMatrix::zeros(n, lambda),
            hist: VecDeque::new(),
            hist_best: Vec::new(),
            hist_median: Vec::new(),
            last_range: f64::INFINITY,
            best: None,
            stop: None,
            work: Work::default(),
            eigen_gap,
            max_generations,
            tol_stagnation,
            params,
            opts,
        }
    }

    /// The options this run was built from.
    pub fn options(&self) -> &CmaOptions {
        &self.opts
    }
    /// The derived strategy parameters.
    pub fn params(&self) -> &StrategyParams {
        &self.params
    }
    /// Current distribution mean.
    pub fn mean(&self) -> &[f64] {
        self.mean.as_slice()
    }
    /// Current step size `σ`.
    pub fn sigma(&self) -> f64 {
        self.sigma
    }
    /// Population size `λ`.
    pub fn population_size(&self) -> usize {
        self.params.lambda
    }
    /// The best told fitness so far and its genome.
    pub fn best(&self) -> Option<(f64, &[f64])> {
        self.best.as_ref().map(|b| (b.fitness, b.x.as_slice()))
    }
    /// The id the next `ask` will give its first candidate.
    pub fn next_candidate_id(&self) -> u64 {
        self.next_id
    }
    /// Condition number of `C` at the last decomposition (full mode) or of
    /// the diagonal (separable mode).
    pub fn condition_number(&self) -> f64 {
        let d = match &self.cov {
            Covariance::Full { d, .. } | Covariance::Separable { d, .. } => d,
        };
        let (lo, hi) = d.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), v| {
            (lo.min(*v), hi.max(*v))
        });
        (hi / lo).powi(2)
    }
    /// Eigendecompositions done so far (0 in separable mode).
    pub fn eigendecompositions(&self) -> u64 {
        match &self.cov {
            Covariance::Full { decompositions, .. } => *decompositions,
            Covariance::Separable { .. } => 0,
        }
    }
    /// Per-coordinate standard deviations `σ √C_ii`.
    pub fn coordinate_stds(&self) -> Vec<f64> {
        match &self.cov {
            Covariance::Full { c, .. } => (0..c.nrows())
                .map(|i| self.sigma * c[(i, i)].sqrt())
                .collect(),
            Covariance::Separable { c, .. } => c.iter().map(|v| self.sigma * v.sqrt()).collect(),
        }
    }

    fn ensure_work(&mut self) {
        let (n, l) = (self.params.n, self.params.lambda);
        let w = &mut self.work;
        if w.scaled.shape() != (n, l) {
            w.scaled = DMatrix::zeros(n, l);
            w.y_sel_t = DMatrix::zeros(l, n);
            w.yw = DVector::zeros(n);
            w.zw = DVector::zeros(n);
            w.bz = DVector::zeros(n);
            w.order = Vec::with_capacity(l);
            w.seen = vec![false; l];
        }
    }

    /// Refresh `B`, `D` when enough updates have accumulated (pycma's
    /// `update_now`).
    fn maybe_decompose(&mut self) {
        let gap = self.eigen_gap;
        let Covariance::Full {
            c,
            b,
            d,
            updates,
            decomposed_at,
            decompositions,
        } = &mut self.cov
        else {
            return;
        };
        if *updates == *decomposed_at || ((*updates - *decomposed_at) as f64) < gap {
            return;
        }
        let n = c.nrows();
        // The updates maintain the lower triangle only: mirror it.
        for j in 0..n {
            for i in j + 1..n {
                c[(j, i)] = c[(i, j)];
            }
        }
        // As pycma: a failed decomposition (non-positive eigenvalue) adds the
        // smallest old variance to the diagonal and tries again.
        for _attempt in 0..4 {
            let (values, vectors) = eigen::symmetric_eigen(Isa::detect(), c.clone());
            let ok = values.iter().all(|v| v.is_finite() && *v > 0.0);
            if ok {
                for (di, ev) in d.iter_mut().zip(values.iter()) {
                    *di = ev.sqrt();
                }
                *b = vectors;
                break;
            }
            let min_d2 = d.iter().fold(f64::INFINITY, |m, v| m.min(*v)).powi(2);
            for i in 0..n {
                c[(i, i)] += min_d2;
            }
            for di in d.iter_mut() {
                *di = (*di * *di + min_d2).sqrt();
            }
        }
        *decomposed_at = *updates;
        *decompositions += 1;
    }

    fn validate_tell(&mut self, scored: &[Scored]) -> Result<u64, OptimError> {
        let first = self.pending.ok_or(OptimError::NoPendingAsk)?;
        let lambda = self.params.lambda;
        if scored.len() != lambda {
            return Err(OptimError::WrongCount {
                got: scored.len(),
                expected: lambda,
            });
        }
        self.ensure_work();
        let seen = &mut self.work.seen;
        seen.iter_mut().for_each(|s| *s = false);
        for s in scored {
            let k = s.id.0.wrapping_sub(first);
            if s.id.0 < first || k >= lambda as u64 {
                return Err(OptimError::UnknownCandidate(s.id));
            }
            if std::mem::replace(&mut seen[k as usize], true) {
                return Err(OptimError::DuplicateCandidate(s.id));
            }
            if !s.fitness.is_finite() {
                return Err(OptimError::NonFiniteFitness {
                    id: s.id,
                    value: s.fitness,
                });
            }
        }
        Ok(first)
    }

    fn update(&mut self, first: u64, scored: &[Scored]) {
        let p = &self.params;
        let (n, lambda, mu) = (p.n, p.lambda, p.mu);
        let nf = n as f64;
        let w = &mut self.work;

        w.order.clear();
        w.order.extend(
            scored
                .iter()
                .map(|s| (s.fitness, s.tie_break, (s.id.0 - first) as usize)),
        );
        w.order
            .sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));

        // Best-so-far bookkeeping uses the distribution the samples came from.
        let f0 = w.order[0].0;
        let evals_after = self.evaluations + lambda as u64;
        if self.best.as_ref().is_none_or(|b| f0 < b.fitness) {
            let k = w.order[0].2;
            let x: Vec<f64> = (0..n)
                .map(|i| self.mean[i] + self.sigma * self.y[(i, k)])
                .collect();
            self.best = Some(Best {
                fitness: f0,
                x,
                evaluations: evals_after,
            });
        }

        // Recombination: y_w and z_w over the μ best.
        w.yw.fill(0.0);
        w.zw.fill(0.0);
        for (rank, &(_, _, k)) in w.order.iter().take(mu).enumerate() {
            let wi = p.weights[rank];
            w.yw.axpy(wi, &self.y.column(k), 1.0);
            w.zw.axpy(wi, &self.z.column(k), 1.0);
        }
        self.mean.axpy(self.sigma, &w.yw, 1.0);

        // Step-size path with C^{-1/2} y_w = B z_w (B, D are those the
        // samples were drawn with).
        match &self.cov {
            Covariance::Full { b, .. } => w.bz.gemv(1.0, b, &w.zw, 0.0),
            Covariance::Separable { .. } => w.bz.copy_from(&w.zw),
        }
        let gen = self.generation + 1;
        self.ps
            .axpy((p.cs * (2.0 - p.cs) * p.mueff).sqrt(), &w.bz, 1.0 - p.cs);
        let ps_sq = self.ps.norm_squared() / (1.0 - math::powf(1.0 - p.cs, 2.0 * gen as f64));
        let hsig = ps_sq / nf < 2.0 + 4.0 / (nf + 1.0);
        let hs = if hsig { 1.0 } else { 0.0 };
        self.pc.axpy(
            hs * (p.cc * (2.0 - p.cc) * p.mueff).sqrt(),
            &w.yw,
            1.0 - p.cc,
        );

        // Covariance: C ← (1 - c1a - cμ Σw) C + c1 pc pcᵀ + cμ Σ w°_i y_i y_iᵀ,
        // w°_i = w_i n / ‖C^{-1/2} y_i‖² = w_i n / ‖z_i‖² for w_i < 0.
        let c1a = p.c1 * (1.0 - (1.0 - hs) * p.cc * (2.0 - p.cc));
        let decay = 1.0 - c1a - p.cmu * p.weight_sum();
        let coef = |rank: usize, k: usize, z: &DMatrix<f64>| -> f64 {
            let wi = p.weights[rank];
            if wi < 0.0 {
                let norm = z.column(k).norm();
                wi * nf / (norm + 1e-9).powi(2)
            } else {
                wi
            }
        };
        match &mut self.cov {
            Covariance::Full { c, updates, .. } => {
                for (rank, &(_, _, k)) in w.order.iter().enumerate() {
                    let a = p.cmu * coef(rank, k, &self.z);
                    let y = self.y.column(k);
                    w.scaled.column_mut(rank).copy_from(&y);
                    w.scaled.column_mut(rank).scale_mut(a);
                    for i in 0..n {
                        w.y_sel_t[(rank, i)] = y[i];
                    }
                }
                // Only the lower triangle is kept up to date (in column
                // panels, so that most of the upper triangle is skipped); the
                // decomposition mirrors it before use.
                let panel = n.div_ceil(4).max(32);
                let mut j0 = 0;
                while j0 < n {
                    let width = panel.min(n - j0);
                    let rows = n - j0;
                    // block ← decay · block + scaled[j0.., :] · y_sel_t[:, j0..]
                    let l = w.scaled.ncols();
                    gemm::gemm(
                        Isa::detect(),
                        (rows, width, l),
                        decay,
                        &mut c.as_mut_slice()[j0 + j0 * n..],
                        n,
                        gemm::Cm {
                            data: &w.scaled.as_slice()[j0..],
                            ld: n,
                        },
                        gemm::Cm {
                            data: &w.y_sel_t.as_slice()[j0 * l..],
                            ld: l,
                        },
                    );
                    let mut block = c.view_mut((j0, j0), (rows, width));
                    block.ger(p.c1, &self.pc.rows(j0, rows), &self.pc.rows(j0, width), 1.0);
                    j0 += width;
                }
                *updates += 1;
            }
            Covariance::Separable { c, d } => {
                c.scale_mut(decay);
                for i in 0..n {
                    c[i] += p.c1 * self.pc[i] * self.pc[i];
                }
                for (rank, &(_, _, k)) in w.order.iter().enumerate() {
                    let a = p.cmu * coef(rank, k, &self.z);
                    if a != 0.0 {
                        for i in 0..n {
                            let yi = self.y[(i, k)];
                            c[i] += a * yi * yi;
                        }
                    }
                }
                for i in 0..n {
                    d[i] = c[i].sqrt();
                }
            }
        }

        // Cumulative step-size adaptation, log-change clipped to ±1 (pycma).
        let s = (p.cs / p.damps) * (self.ps.norm() / p.chi_n - 1.0);
        self.sigma *= math::exp(s.clamp(-1.0, 1.0));

        // Histories for the stop tests.
        let f_last = w.order[lambda - 1].0;
        let median = if lambda % 2 == 1 {
            w.order[lambda / 2].0
        } else {
            0.5 * (w.order[lambda / 2 - 1].0 + w.order[lambda / 2].0)
        };
        self.last_range = f_last - f0;
        self.hist.push_front(f0);
        let window = self.hist_window();
        self.hist.truncate(window);
        if gen.is_multiple_of(5) {
            self.hist_best.push(f0);
            self.hist_median.push(median);
            if self.hist_best.len() > HIST_LONG_CAP {
                self.hist_best.remove(0);
                self.hist_median.remove(0);
            }
        }

        self.generation = gen;
        self.evaluations = evals_after;
        self.pending = None;
        self.stop = self.check_stop(f0);
    }

    fn check_stop(&self, f0: f64) -> Option<StopReason> {
        let o = &self.opts;
        let (n, lambda) = (self.params.n, self.params.lambda);
        if let Some(t) = o.target_fitness {
            if self.best.as_ref().is_some_and(|b| b.fitness <= t) || f0 <= t {
                return Some(StopReason::TargetFitness);
            }
        }
        if o.max_evaluations.is_some_and(|m| self.evaluations >= m) {
            return Some(StopReason::MaxEvals);
        }
        if self.generation >= self.max_generations {
            return Some(StopReason::Other("maxiter".into()));
        }
        let stds = self.coordinate_stds();
        if o.tol_fac_up_x > 0.0 && stds.iter().any(|s| *s > o.sigma0 * o.tol_fac_up_x) {
            return Some(StopReason::Other("tolfacupx".into()));
        }
        if o.tol_x > 0.0
            && stds.iter().all(|s| *s < o.tol_x)
            && self.pc.iter().all(|v| (self.sigma * v).abs() < o.tol_x)
        {
            return Some(StopReason::TolX);
        }
        // Unlike pycma, tolfun waits for a full history window: a generation
        // tied at the Vickrey threshold right after the threshold was set
        // would otherwise look like a flat history of length two.
        let hist_full = self.hist.len() >= self.hist_window();
        if o.tol_fun > 0.0 && hist_full && self.last_range < o.tol_fun {
            let (lo, hi) = self
                .hist
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
                    (lo.min(*v), hi.max(*v))
                });
            if hi - lo < o.tol_fun {
                return Some(StopReason::TolFun);
            }
        }
        if self.tol_stagnation > 0 && self.stagnated(n, lambda) {
            return Some(StopReason::Stagnation);
        }
        if o.tol_condition_cov > 0.0 && self.condition_number() > o.tol_condition_cov {
            return Some(StopReason::ConditionCov);
        }
        None
    }

    /// Length of the `tolfun` history: `⌊10 + 30 n / λ⌋` generations.
    fn hist_window(&self) -> usize {
        let (n, lambda) = (self.params.n as f64, self.params.lambda as f64);
        ((10.0 + 30.0 * n / lambda).floor() as usize).max(1)
    }

    /// pycma's `tolstagnation`: over the sparse (every fifth generation)
    /// histories, the median of the newest `l` entries of both the best and
    /// the median fitness is no better than that of the `l` before.
    fn stagnated(&self, n: usize, lambda: usize) -> bool {
        let ts = self.tol_stagnation as f64;
        let len = self.hist_best.len();
        let l = (ts / 10.0).max(len as f64 / 10.0);
        if l > self.generation as f64 {
            return false;
        }
        let l = l as usize;
        let since_best = self
            .best
            .as_ref()
            .map_or(0, |b| self.evaluations - b.evaluations);
        if !((self.generation as f64) > n as f64 * (5.0 + 100.0 / lambda as f64)
            && since_best as f64 / lambda as f64 > ts / 2.0
            && len > 100
            && 2 * l < len)
        {
            return false;
        }
        let med = |v: &[f64]| -> f64 {
            let mut s = v.to_vec();
            s.sort_by(f64::total_cmp);
            let m = s.len();
            if m % 2 == 1 {
                s[m / 2]
            } else {
                0.5 * (s[m / 2 - 1] + s[m / 2])
            }
        };
        let newest = |v: &[f64]| med(&v[len - l..]);
        let before = |v: &[f64]| med(&v[len - 2 * l..len - l]);
        newest(&self.hist_median) >= before(&self.hist_median)
            && newest(&self.hist_best) >= before(&self.hist_best)
    }
}

impl Optimizer for CmaEs {
    fn ask(&mut self) -> Result<Vec<Candidate>, OptimError> {
        if self.pending.is_some() {
            return Err(OptimError::AskPending {
                pending: self.params.lambda,
            });
        }
        self.ensure_work();
        self.maybe_decompose();
        let (n, lambda) = (self.params.n, self.params.lambda);
        for v in self.z.iter_mut() {
            *v = self.rng.sample(StandardNormal);
        }
        match &self.cov {
            Covariance::Full { b, d, .. } => {
                let scaled = &mut self.work.scaled;
                for k in 0..lambda {
                    for i in 0..n {
                        scaled[(i, k)] = d[i] * self.z[(i, k)];
                    }
                }
                gemm::gemm_mat(Isa::detect(), 0.0, &mut self.y, b, scaled);
            }
            Covariance::Separable { d, .. } => {
                for k in 0..lambda {
                    for i in 0..n {
                        self.y[(i, k)] = d[i] * self.z[(i, k)];
                    }
                }
            }
        }
        let first = self.next_id;
        let out = (0..lambda)
            .map(|k| {
                let x: Vec<f64> = (0..n)
                    .map(|i| self.mean[i] + self.sigma * self.y[(i, k)])
                    .collect();
                Candidate {
                    id: CandidateId(first + k as u64),
                    genome: common::Genome::Dense(x),
                }
            })
            .collect();
        self.next_id = first + lambda as u64;
        self.pending = Some(first);
        Ok(out)
    }

    fn tell(&mut self, scored: &[Scored]) -> Result<(), OptimError> {
        let first = self.validate_tell(scored)?;
        self.update(first, scored);
        Ok(())
    }

    fn stop(&self) -> Option<StopReason> {
        self.stop.clone()
    }

    fn generation(&self) -> u64 {
        self.generation
    }

    fn evaluations(&self) -> u64 {
        self.evaluations
    }
}

#[cfg(test)]
mod tests;
