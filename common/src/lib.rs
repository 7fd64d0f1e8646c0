//! # common
//!
//! The stochastic Tolman maze experiment as a pure, synchronous, seeded
//! library (no I/O, no async, no global state).

pub mod controller;
pub mod epoch;
pub mod error;
pub mod eval;
pub mod experiment;
pub mod fitness;
pub mod genome;
pub mod geom;
pub mod maze;
pub mod neat_net;
pub mod noise;
pub mod oracle;
pub mod robot;
pub mod seeds;
pub mod sensors;
pub mod spec;

pub use epoch::{epochs, run_epoch, EpochDesc, EpochOutcome, PreparedEpoch, Trajectory};
pub use error::Error;
pub use eval::{evaluate_batch, EvalError, GenomeEval};
pub use experiment::Experiment;
pub use spec::{ExperimentSpec, FitnessKind, SpecError};

pub use genome::Genome;
pub use neat_net::{
    NeatLimits, NeatLink, NeatNetwork, NeatNetworkDesc, NeatNode, NeatNodeKind, NetError,
};
