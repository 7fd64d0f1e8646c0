//! Restarts around the core: IPOP and BIPOP CMA-ES.
//!
//! IPOP (Auger and Hansen, CEC 2005): whenever a run stops for a reason
//! other than the budget or the target, start a new one with the population
//! size multiplied by `population_factor` (2 by default).
//! BIPOP (Hansen, GECCO 2009 BBOB workshop), as pycma's `fmin` does it:
//! after the first run, interleave "large" runs (the IPOP sequence) with
//! "small" runs, whichever regime has spent fewer evaluations so far goes
//! next; a small run uses `λ = ⌊λ_0 (λ_last-large / λ_0)^(U²)⌋`,
//! `σ = σ0 · 0.01^U` and at most half the evaluations of all large runs.
//!
//! [`Restarts`] is itself an [`Optimizer`]: candidate ids stay unique and
//! consecutive across restarts, and the whole driver is serde.

use common::math;
use rand::{Rng, RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::{CmaEs, CmaOptions};
use crate::optim::{Candidate, OptimError, Optimizer, Scored, StopReason};

/// Which restart scheme.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RestartStrategy {
    /// Increasing population size.
    Ipop,
    /// Interleaved small and large populations.
    Bipop,
}

/// Options of the restart driver.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RestartOptions {
    /// Template of every run: `x0`, `σ0`, `λ0`, tolerances. Its
    /// `max_evaluations` and `target_fitness` are the whole driver's; its
    /// `seed` seeds the driver, which draws each run's seed.
    pub base: CmaOptions,
    /// IPOP or BIPOP.
    pub strategy: RestartStrategy,
    /// Maximum number of large-population restarts after the first run
    /// (pycma: 9); BIPOP's small runs do not count.
    pub max_restarts: u32,
    /// Population multiplier between large runs (pycma `incpopsize`: 2).
    pub population_factor: f64,
    /// When set, each restart draws its `x0` uniformly from
    /// `[low, high]^n` instead of reusing `base.x0`.
    pub x0_box: Option<(f64, f64)>,
}

impl RestartOptions {
    /// IPOP with pycma's defaults (9 restarts, factor 2, same `x0`).
    pub fn ipop(base: CmaOptions) -> Self {
        RestartOptions {
            base,
            strategy: RestartStrategy::Ipop,
            max_restarts: 9,
            population_factor: 2.0,
            x0_box: None,
        }
    }
    /// BIPOP with pycma's defaults.
    pub fn bipop(base: CmaOptions) -> Self {
        RestartOptions {
            strategy: RestartStrategy::Bipop,
            ..Self::ipop(base)
        }
    }
    /// Draw each restart's `x0` from `[low, high]^n`.
    pub fn x0_box(mut self, low: f64, high: f64) -> Self {
        self.x0_box = Some((low, high));
        self
    }
    /// Maximum number of restarts.
    pub fn max_restarts(mut self, restarts: u32) -> Self {
        self.max_restarts = restarts;
        self
    }

    /// Validate and create the driver (and its first run).
    pub fn build(self) -> Result<Restarts, OptimError> {
        self.base.validate()?;
        let bad = |field: &str, message: String| {
            Err(OptimError::InvalidOption {
                field: field.to_string(),
                message,
            })
        };
        if !(self.population_factor.is_finite() && self.population_factor >= 1.0) {
            return bad(
                "population_factor",
                format!("is {} (must be finite and >= 1)", self.population_factor),
            );
        }
        if let Some((lo, hi)) = self.x0_box {
            if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                return bad(
                    "x0_box",
                    format!("is ({lo}, {hi}) (need finite low < high)"),
                );
            }
        }
        let mut rng = ChaCha8Rng::seed_from_u64(self.base.seed);
        let first = self.base.clone().seed(rng.next_u64());
        let current = first.build()?;
        Ok(Restarts {
            lambda0: current.population_size(),
            current,
            opts: self,
            rng,
            restarts: 0,
            large_runs: 0,
            small_evals: 0,
            large_evals: 0,
            last_large_lambda: 0,
            current_is_small: true,
            evals_before: 0,
            generations_before: 0,
            best: None,
            stop: None,
            history: Vec::new(),
        })
    }
}

/// One finished run of the driver.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunRecord {
    /// Population size of the run.
    pub population_size: usize,
    /// Evaluations it used.
    pub evaluations: u64,
    /// Why it stopped.
    pub reason: StopReason,
    /// Its best told fitness.
    pub best_fitness: Option<f64>,
}

/// IPOP/BIPOP CMA-ES: create with [`RestartOptions::build`].
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Restarts {
    opts: RestartOptions,
    current: CmaEs,
    rng: ChaCha8Rng,
    lambda0: usize,
    restarts: u32,
    large_runs: u32,
    small_evals: u64,
    large_evals: u64,
    last_large_lambda: usize,
    current_is_small: bool,
    evals_before: u64,
    generations_before: u64,
    best: Option<(f64, Vec<f64>)>,
    stop: Option<StopReason>,
    history: Vec<RunRecord>,
}

impl Restarts {
    /// The run in progress.
    pub fn current(&self) -> &CmaEs {
        &self.current
    }
    /// Restarts done, small BIPOP runs included (0 during the first run).
    pub fn restarts(&self) -> u32 {
        self.restarts
    }
    /// The finished runs, oldest first.
    pub fn history(&self) -> &[RunRecord] {
        &self.history
    }
    /// Best told fitness over all runs and its genome.
    pub fn best(&self) -> Option<(f64, &[f64])> {
        self.best.as_ref().map(|(f, x)| (*f, x.as_slice()))
    }

    fn finish_run(&mut self, reason: StopReason) {
        let evals = self.current.evaluations();
        self.history.push(RunRecord {
            population_size: self.current.population_size(),
            evaluations: evals,
            reason: reason.clone(),
            best_fitness: self.current.best().map(|b| b.0),
        });
        if self.current_is_small {
            self.small_evals += evals;
        } else {
            self.large_evals += evals;
        }
        self.evals_before += evals;
        self.generations_before += self.current.generation();
        let small = self.opts.strategy == RestartStrategy::Bipop
            && self.small_evals < self.large_evals.max(1);
        // As pycma: only large runs count against `max_restarts`.
        let terminal = matches!(reason, StopReason::TargetFitness | StopReason::MaxEvals)
            || (!small && self.large_runs >= self.opts.max_restarts);
        if terminal {
            self.stop = Some(reason);
            return;
        }
        self.restarts += 1;
        let base = &self.opts.base;
        let mut next = base.clone().seed(self.rng.next_u64());
        next.first_candidate_id = self.current.next_candidate_id();
        if let Some(m) = base.max_evaluations {
            next.max_evaluations = Some(m.saturating_sub(self.evals_before).max(1));
        }
        if let Some((lo, hi)) = self.opts.x0_box {
            next.x0 = (0..base.dimension())
                .map(|_| self.rng.random_range(lo..hi))
                .collect();
        }
        let factor = self.opts.population_factor;
        if small {
            let u1: f64 = self.rng.random();
            let u2: f64 = self.rng.random();
            let ratio = self.last_large_lambda.max(self.lambda0) as f64 / self.lambda0 as f64;
            let lambda = ((self.lambda0 as f64) * math::powf(ratio, u1 * u1)).floor() as usize;
            next.population_size = Some(lambda.max(2));
            next.sigma0 = base.sigma0 * math::powf(0.01, u2);
            // At most half the evaluations of all large runs.
            let cap = (self.large_evals / 2).max(lambda as u64);
            next.max_evaluations = Some(next.max_evaluations.map_or(cap, |m| m.min(cap)));
        } else {
            self.large_runs += 1;
            let lambda =
                (self.lambda0 as f64 * factor.powi(self.large_runs as i32)).round() as usize;
            next.population_size = Some(lambda.max(2));
            self.last_large_lambda = lambda;
        }
        self.current_is_small = small;
        match next.build() {
            Ok(es) => self.current = es,
            Err(e) => self.stop = Some(StopReason::Other(format!("restart failed: {e}"))),
        }
    }
}

impl Optimizer for Restarts {
    fn ask(&mut self) -> Result<Vec<Candidate>, OptimError> {
        self.current.ask()
    }

    fn tell(&mut self, scored: &[Scored]) -> Result<(), OptimError> {
        self.current.tell(scored)?;
        if let Some((f, x)) = self.current.best() {
            if self.best.as_ref().is_none_or(|b| f < b.0) {
                self.best = Some((f, x.to_vec()));
            }
        }
        if let Some(reason) = self.current.stop() {
            // A small BIPOP run that spent its own cap is not the driver's
            // budget: only the driver's total decides.
            let reason = match reason {
                StopReason::MaxEvals
                    if self
                        .opts
                        .base
                        .max_evaluations
                        .is_none_or(|m| self.evals_before + self.current.evaluations() < m) =>
                {
                    StopReason::Other("run budget".into())
                }
                r => r,
            };
            self.finish_run(reason);
        }
        Ok(())
    }

    fn stop(&self) -> Option<StopReason> {
        self.stop.clone()
    }

    fn generation(&self) -> u64 {
        self.generations_before
            + if self.stop.is_some() {
                0
            } else {
                self.current.generation()
            }
    }

    fn evaluations(&self) -> u64 {
        self.evals_before
            + if self.stop.is_some() {
                0
            } else {
                self.current.evaluations()
            }
    }
}
