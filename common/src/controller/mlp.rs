//! The reactive MLP baseline: 8 -> 4 tanh -> 2 tanh, biases on both layers,
//! 46 weights (SPEC §8). (Implementation in progress.)

use serde::{Deserialize, Serialize};

/// MLP architecture. Only the hidden width is configurable (default 4).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MlpSpec {
    /// Hidden tanh units (paper: 4, giving 46 weights).
    pub hidden: usize,
}

impl Default for MlpSpec {
    fn default() -> Self {
        Self { hidden: 4 }
    }
}
