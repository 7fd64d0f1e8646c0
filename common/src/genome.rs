//! What an optimiser hands to the evaluator: a dense real vector (CMA-ES on
//! the MLP weights or the ESN readout) or a NEAT network description.

use serde::{Deserialize, Serialize};

use crate::neat_net::NeatNetworkDesc;

/// One candidate controller's parameters, as they travel to a worker.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Genome {
    /// Real parameters: the MLP's 46 weights or the ESN readout (`2N`, plus
    /// 18 with direct links).
    Dense(Vec<f64>),
    /// A NEAT network (the phenotype's plain description).
    Neat(NeatNetworkDesc),
}
