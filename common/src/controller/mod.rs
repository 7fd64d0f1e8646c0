//! Controllers (SPEC §8): 8 sensor readings in, 2 wheel commands in
//! `[-1, 1]` out (left, right).
//!
//! Precision: controller state and arithmetic are `f32` (twice the SIMD lanes
//! of `f64` on the hot path, and far more precision than 2%-noisy sensors
//! need); geometry and kinematics are `f64`.
//!
//! Interface contract (shared by the epoch runner and the controllers):
//! - [`ControllerSpec`] is the serde configuration (`[controller]` table,
//!   `kind = "mlp" | "esn" | "neat"`).
//! - [`ControllerContext`] holds what is fixed for a whole run (the ESN
//!   reservoir), built once by the master from the spec and the run seed and
//!   shipped to workers; workers never draw it.
//! - [`build`] turns (spec, context, genome) into a ready [`Controller`],
//!   validating the genome (length, finiteness, NEAT structure).

pub mod esn;
pub mod mlp;
pub mod neat;
pub mod tanh;

use serde::{Deserialize, Serialize};

use crate::genome::Genome;

/// Number of sensor inputs.
pub const N_SENSORS: usize = 8;
/// Number of wheel outputs (left, right).
pub const N_WHEELS: usize = 2;

/// A controller with internal state (ESN reservoir, NEAT recurrences).
pub trait Controller {
    /// Back to the start-of-epoch state (`x(0) = 0`).
    fn reset(&mut self);
    /// One step: sensor readings in `[0, 1]` to wheel commands in `[-1, 1]`.
    fn step(&mut self, sensors: &[f32; N_SENSORS], wheels: &mut [f32; N_WHEELS]);
}

/// Which controller, with its architecture parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub enum ControllerSpec {
    Mlp(mlp::MlpSpec),
    Esn(esn::EsnSpec),
    Neat(neat::NeatSpec),
}

impl Default for ControllerSpec {
    fn default() -> Self {
        ControllerSpec::Esn(esn::EsnSpec::default())
    }
}

/// What is fixed for a whole run and travels with the experiment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum ControllerContext {
    /// MLP and NEAT need nothing beyond the genome.
    None,
    /// The ESN's `W` and `W_in`.
    Esn(esn::Reservoir),
}

/// Why a controller could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ControllerError {
    #[error("genome has {got} parameters, the {controller} controller needs {expected}")]
    WrongLength {
        controller: &'static str,
        got: usize,
        expected: usize,
    },
    #[error("genome parameter {index} is not finite ({value})")]
    NonFinite { index: usize, value: f64 },
    #[error("a {controller} controller needs a {expected} genome")]
    WrongGenomeKind {
        controller: &'static str,
        expected: &'static str,
    },
    #[error("the controller context does not match the controller spec: {0}")]
    ContextMismatch(String),
    #[error(transparent)]
    Neat(#[from] crate::neat_net::NetError),
}
