//! NEAT networks as controllers: outputs `y ∈ [0, 1]` drive their wheels at
//! `2y - 1` (SPEC §8). (Implementation in progress.)

use serde::{Deserialize, Serialize};

use crate::neat_net::NeatLimits;

/// NEAT controller options: the size caps of an accepted network.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NeatSpec {
    pub limits: NeatLimits,
}
