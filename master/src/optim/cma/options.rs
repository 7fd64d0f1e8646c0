//! Options of [`CmaEs`], validated by [`CmaOptions::build`].
//!
//! Defaults are pycma's (`cma.CMAOptions()`, version 4.x) where pycma has
//! the option; every one is a plain serde field so that an experiment file
//! can set it.

use common::math;
use serde::{Deserialize, Serialize};

use super::CmaEs;
use crate::optim::OptimError;

/// Full or diagonal covariance.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CovarianceMode {
    /// A full `n × n` covariance matrix (default): invariant to rotations,
    /// `O(n²)` per sample plus a lazy `O(n³)` eigendecomposition.
    #[default]
    Full,
    /// Separable CMA-ES (Ros and Hansen, PPSN 2008): a diagonal covariance,
    /// `O(n)` per sample, with pycma's `*_sep` learning rates; for large `n`.
    Separable,
}

/// Every option of one CMA-ES run. Build with [`CmaOptions::new`] and the
/// chained setters, then [`CmaOptions::build`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CmaOptions {
    /// Initial mean `x0` (its length is the dimension `n`).
    pub x0: Vec<f64>,
    /// Initial step size `σ0` (in the units of the genome), > 0.
    pub sigma0: f64,
    /// Population size `λ`; `None` = `4 + ⌊3 ln n⌋`. At least 2.
    pub population_size: Option<usize>,
    /// Seed of the generator (ChaCha8).
    pub seed: u64,
    /// Full or separable covariance.
    pub covariance: CovarianceMode,
    /// Active covariance update with negative weights (pycma's default).
    pub active: bool,
    /// Multiplier on pycma's lazy eigendecomposition gap
    /// `1/(c1+cμ)/n/10` generations: 1 = pycma's rate, larger = rarer
    /// decompositions (cheaper, slightly staler sampling). > 0.
    ///
    /// Default 20: nalgebra's eigensolver (which [`super::eigen`] follows
    /// bit for bit) is slower than LAPACK (1.7-5 ms of CPU at n = 200, by
    /// machine), so at pycma's rate ask + tell cost 50-130 µs per
    /// evaluation at n = 200; at 20× they cost 8-20 µs, and the median
    /// evaluations to 1e-8 moved by less than 4% at n = 10 (sphere,
    /// ellipsoid, rosenbrock, 51 seeds) and 1.2% on the n = 40 ellipsoid.
    pub eigen_gap_factor: f64,
    /// Identifier of the first candidate; the rest follow consecutively.
    pub first_candidate_id: u64,
    /// Stop once this many evaluations have been told (`MaxEvals`).
    pub max_evaluations: Option<u64>,
    /// Stop after this many generations (`Other("maxiter")`); `None` =
    /// pycma's `100 + 150 (n+3)² / √λ`.
    pub max_generations: Option<u64>,
    /// Stop when a told fitness is `<=` this (`TargetFitness`).
    pub target_fitness: Option<f64>,
    /// `TolFun`: the told fitness range of the generation and that of the
    /// best over the last `⌊10 + 30 n/λ⌋` generations are both below this
    /// (checked once that window is full); 0 = off.
    pub tol_fun: f64,
    /// `TolX`: every `σ √C_ii` and every `σ |p_c,i|` below this; 0 = off.
    pub tol_x: f64,
    /// `ConditionCov`: condition number of `C` above this; 0 = off.
    pub tol_condition_cov: f64,
    /// `Stagnation` (pycma's `tolstagnation`, in generations); `None` =
    /// pycma's `100 + 100 n^1.5 / λ`; `Some(0)` = off.
    pub tol_stagnation: Option<u64>,
    /// `Other("tolfacupx")`: some `σ √C_ii` grew above `σ0` times this
    /// (σ0 far too small); 0 = off.
    pub tol_fac_up_x: f64,
}

impl CmaOptions {
    /// Options with pycma's defaults around `x0` and `σ0`.
    pub fn new(x0: Vec<f64>, sigma0: f64) -> Self {
        CmaOptions {
            x0,
            sigma0,
            population_size: None,
            seed: 0,
            covariance: CovarianceMode::Full,
            active: true,
            eigen_gap_factor: DEFAULT_EIGEN_GAP_FACTOR,
            first_candidate_id: 0,
            max_evaluations: None,
            max_generations: None,
            target_fitness: None,
            tol_fun: 1e-11,
            tol_x: 1e-11,
            tol_condition_cov: 1e14,
            tol_stagnation: None,
            tol_fac_up_x: 1e3,
        }
    }

    /// Population size `λ` (>= 2).
    pub fn population_size(mut self, lambda: usize) -> Self {
        self.population_size = Some(lambda);
        self
    }
    /// Seed of the generator.
    pub fn seed(mut self, seed: u64) -> Self {
        self.seed = seed;
        self
    }
    /// Full or separable covariance.
    pub fn covariance(mut self, mode: CovarianceMode) -> Self {
        self.covariance = mode;
        self
    }
    /// Active (negative-weight) covariance update on or off.
    pub fn active(mut self, on: bool) -> Self {
        self.active = on;
        self
    }
    /// Multiplier on pycma's eigendecomposition gap (> 0).
    pub fn eigen_gap_factor(mut self, factor: f64) -> Self {
        self.eigen_gap_factor = factor;
        self
    }
    /// Identifier of the first candidate.
    pub fn first_candidate_id(mut self, id: u64) -> Self {
        self.first_candidate_id = id;
        self
    }
    /// Evaluation budget.
    pub fn max_evaluations(mut self, evals: u64) -> Self {
        self.max_evaluations = Some(evals);
        self
    }
    /// Generation budget.
    pub fn max_generations(mut self, generations: u64) -> Self {
        self.max_generations = Some(generations);
        self
    }
    /// Target fitness (stop when reached).
    pub fn target_fitness(mut self, target: f64) -> Self {
        self.target_fitness = Some(target);
        self
    }
    /// `tolfun` (0 = off).
    pub fn tol_fun(mut self, tol: f64) -> Self {
        self.tol_fun = tol;
        self
    }
    /// `tolx` (0 = off).
    pub fn tol_x(mut self, tol: f64) -> Self {
        self.tol_x = tol;
        self
    }
    /// `tolconditioncov` (0 = off).
    pub fn tol_condition_cov(mut self, tol: f64) -> Self {
        self.tol_condition_cov = tol;
        self
    }
    /// `tolstagnation` in generations (0 = off).
    pub fn tol_stagnation(mut self, generations: u64) -> Self {
        self.tol_stagnation = Some(generations);
        self
    }
    /// `tolfacupx` (0 = off).
    pub fn tol_fac_up_x(mut self, tol: f64) -> Self {
        self.tol_fac_up_x = tol;
        self
    }

    /// The dimension `n`.
    pub fn dimension(&self) -> usize {
        self.x0.len()
    }

    /// `λ` as it will be used (the default when unset).
    pub fn effective_population_size(&self) -> usize {
        self.population_size
            .unwrap_or_else(|| default_population_size(self.dimension()))
    }

    /// Check every option; the error names the first bad one.
    pub fn validate(&self) -> Result<(), OptimError> {
        let bad = |field: &str, message: String| {
            Err(OptimError::InvalidOption {
                field: field.to_string(),
                message,
            })
        };
        if self.x0.is_empty() {
            return bad("x0", "must have at least one coordinate".into());
        }
        if let Some(i) = self.x0.iter().position(|v| !v.is_finite()) {
            return bad(
                "x0",
                format!("coordinate {i} is {} (must be finite)", self.x0[i]),
            );
        }
        if !(self.sigma0.is_finite() && self.sigma0 > 0.0) {
            return bad(
                "sigma0",
                format!("is {} (must be finite and > 0)", self.sigma0),
            );
        }
        if let Some(l) = self.population_size {
            if l < 2 {
                return bad("population_size", format!("is {l} (must be >= 2)"));
            }
        }
        if !(self.eigen_gap_factor.is_finite() && self.eigen_gap_factor > 0.0) {
            return bad(
                "eigen_gap_factor",
                format!(
                    "is {} (must be finite and > 0; 1 = pycma)",
                    self.eigen_gap_factor
                ),
            );
        }
        if let Some(t) = self.target_fitness {
            if t.is_nan() {
                return bad("target_fitness", "is NaN".into());
            }
        }
        for (field, v) in [
            ("tol_fun", self.tol_fun),
            ("tol_x", self.tol_x),
            ("tol_condition_cov", self.tol_condition_cov),
            ("tol_fac_up_x", self.tol_fac_up_x),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(field, format!("is {v} (must be finite and >= 0; 0 = off)"));
            }
        }
        if self.max_evaluations == Some(0) {
            return bad("max_evaluations", "is 0 (must be >= 1 or unset)".into());
        }
        if self.max_generations == Some(0) {
            return bad("max_generations", "is 0 (must be >= 1 or unset)".into());
        }
        Ok(())
    }

    /// Validate and create the optimiser.
    pub fn build(self) -> Result<CmaEs, OptimError> {
        self.validate()?;
        Ok(CmaEs::from_valid_options(self))
    }
}

/// Default of [`CmaOptions::eigen_gap_factor`].
pub const DEFAULT_EIGEN_GAP_FACTOR: f64 = 20.0;

/// `λ = 4 + ⌊3 ln n⌋`.
pub fn default_population_size(n: usize) -> usize {
    4 + (3.0 * math::ln(n.max(1) as f64)).floor() as usize
}

#[cfg(test)]
mod tests {
    use super::*;

    fn field_of(r: Result<CmaEs, OptimError>) -> String {
        match r {
            Err(OptimError::InvalidOption { field, .. }) => field,
            Err(e) => panic!("unexpected error {e}"),
            Ok(_) => panic!("accepted bad options"),
        }
    }

    #[test]
    fn builder_names_the_bad_option() {
        assert_eq!(field_of(CmaOptions::new(vec![], 1.0).build()), "x0");
        assert_eq!(field_of(CmaOptions::new(vec![f64::NAN], 1.0).build()), "x0");
        assert_eq!(field_of(CmaOptions::new(vec![0.0], 0.0).build()), "sigma0");
        assert_eq!(
            field_of(CmaOptions::new(vec![0.0], f64::INFINITY).build()),
            "sigma0"
        );
        assert_eq!(
            field_of(CmaOptions::new(vec![0.0], 1.0).population_size(1).build()),
            "population_size"
        );
        assert_eq!(
            field_of(
                CmaOptions::new(vec![0.0], 1.0)
                    .eigen_gap_factor(0.0)
                    .build()
            ),
            "eigen_gap_factor"
        );
        assert_eq!(
            field_of(CmaOptions::new(vec![0.0], 1.0).tol_x(-1.0).build()),
            "tol_x"
        );
        assert_eq!(
            field_of(
                CmaOptions::new(vec![0.0], 1.0)
                    .target_fitness(f64::NAN)
                    .build()
            ),
            "target_fitness"
        );
        assert_eq!(
            field_of(CmaOptions::new(vec![0.0], 1.0).max_evaluations(0).build()),
            "max_evaluations"
        );
        assert!(CmaOptions::new(vec![0.0; 3], 0.5).build().is_ok());
    }

    #[test]
    fn default_population_size_is_4_plus_3_ln_n() {
        assert_eq!(default_population_size(10), 10);
        assert_eq!(default_population_size(200), 19);
        assert_eq!(default_population_size(2), 6);
        assert_eq!(default_population_size(1), 4);
    }
}
