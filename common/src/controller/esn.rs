//! The Echo State Network (SPEC §8). (Implementation in progress.)

use serde::{Deserialize, Serialize};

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
