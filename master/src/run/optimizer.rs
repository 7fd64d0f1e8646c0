//! The optimiser of a run, as one serde type so that a checkpoint holds it
//! whole: CMA-ES (optionally with IPOP restarts) or NEAT, built from the run
//! configuration.

use serde::{Deserialize, Serialize};

use crate::config::{OptimizerConfig, RunConfig};
use crate::optim::cma::{CmaEs, CovarianceMode, RestartOptions, Restarts};
use crate::optim::neat::{Neat, NeatParams};
use crate::optim::{Candidate, OptimError, Optimizer, Scored, StopReason};

use super::RunError;

/// One of the optimisers a run can use.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[allow(clippy::large_enum_variant)]
pub enum RunOptimizer {
    Cma(CmaEs),
    Restarts(Restarts),
    Neat(Neat),
}

impl RunOptimizer {
    /// Build the optimiser of `cfg` with the run's seed (tag "optimizer").
    pub fn new(cfg: &RunConfig, run_seed: u64) -> Result<Self, RunError> {
        let seed = common::seeds::derive(run_seed, "optimizer", 0, 0);
        match &cfg.optimizer {
            OptimizerConfig::Cma(c) => {
                let n = cfg.experiment.controller.genome_len().ok_or_else(|| {
                    RunError::Experiment("CMA-ES needs a controller with a dense genome".into())
                })?;
                let mut opts = CmaEs::builder(vec![0.0; n], c.sigma0)
                    .seed(seed)
                    .max_evaluations(cfg.run.budget);
                if let Some(l) = c.lambda {
                    opts = opts.population_size(l);
                }
                if c.separable {
                    opts = opts.covariance(CovarianceMode::Separable);
                }
                if c.ipop {
                    Ok(RunOptimizer::Restarts(RestartOptions::ipop(opts).build()?))
                } else {
                    Ok(RunOptimizer::Cma(opts.build()?))
                }
            }
            OptimizerConfig::Neat(c) => {
                let overrides = (!c.overrides.is_empty()).then_some(&c.overrides);
                let params = NeatParams::from_preset(&c.preset, overrides)?;
                let n_in = common::controller::N_SENSORS;
                let n_out = common::controller::N_WHEELS;
                Ok(RunOptimizer::Neat(Neat::new(params, n_in, n_out, seed)?))
            }
        }
    }

    /// `σ` of CMA-ES, or the species count of NEAT (for `generations.csv`).
    pub fn spread(&self) -> f64 {
        match self {
            RunOptimizer::Cma(c) => c.sigma(),
            RunOptimizer::Restarts(r) => r.current().sigma(),
            RunOptimizer::Neat(n) => n.species().len() as f64,
        }
    }

    fn inner(&mut self) -> &mut dyn Optimizer {
        match self {
            RunOptimizer::Cma(c) => c,
            RunOptimizer::Restarts(r) => r,
            RunOptimizer::Neat(n) => n,
        }
    }

    fn inner_ref(&self) -> &dyn Optimizer {
        match self {
            RunOptimizer::Cma(c) => c,
            RunOptimizer::Restarts(r) => r,
            RunOptimizer::Neat(n) => n,
        }
    }
}

impl Optimizer for RunOptimizer {
    fn ask(&mut self) -> Result<Vec<Candidate>, OptimError> {
        self.inner().ask()
    }
    fn tell(&mut self, scored: &[Scored]) -> Result<(), OptimError> {
        self.inner().tell(scored)
    }
    fn stop(&self) -> Option<StopReason> {
        match self {
            // The budget is the loop's; NEAT has no other stop.
            RunOptimizer::Neat(_) => None,
            other => other.inner_ref().stop(),
        }
    }
    fn generation(&self) -> u64 {
        self.inner_ref().generation()
    }
    fn evaluations(&self) -> u64 {
        self.inner_ref().evaluations()
    }
}
