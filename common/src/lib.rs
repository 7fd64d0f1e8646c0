//! # common
//!
//! The stochastic Tolman maze experiment as a pure, synchronous, seeded
//! library (no I/O, no async, no global state).
//!
//! - [`spec`]: the experiment file (TOML), defaults and validation;
//! - [`seeds`]: every random stream from `(run_seed, tag, generation, index)`;
//! - [`maze`], [`robot`], [`sensors`], [`noise`], [`geom`]: the world;
//! - [`epoch`]: a generation's epochs and the runner of one epoch;
//! - [`fitness`]: `F_mse`, `F_d`, `F_i`;
//! - [`experiment`], [`eval`]: the batch entry point workers call;
//! - [`controller`]: MLP, ESN and NEAT controllers; [`oracle`]: a
//!   hand-written one with explicit memory.
//!
//! ```
//! use common::controller::{mlp::MlpSpec, ControllerSpec};
//! use common::{epochs, evaluate_batch, Experiment, ExperimentSpec, Genome};
//!
//! let spec = ExperimentSpec {
//!     controller: ControllerSpec::Mlp(MlpSpec::default()),
//!     ..ExperimentSpec::from_toml_str("[epoch]\nepochs = 2\n").unwrap()
//! };
//! let exp = Experiment::new(spec, 42).unwrap(); // validated, context drawn
//! let k = exp.spec().epoch.epochs as usize;
//! let gen0 = epochs(exp.spec(), 42, common::seeds::TAG_TRAIN, 0, k);
//! let evals = evaluate_batch(&exp, &gen0, &[Genome::Dense(vec![0.1; 46])]).unwrap();
//! assert_eq!(evals[0].outcomes.len(), 2);
//! assert!(evals[0].fitness.is_finite());
//! ```

pub mod controller;
#[cfg(feature = "draw")]
pub mod draw;
pub mod epoch;
pub mod error;
pub mod eval;
pub mod experiment;
pub mod fitness;
pub mod genome;
pub mod geom;
pub mod lockstep;
pub mod math;
pub mod maze;
pub mod neat_net;
pub mod noise;
pub mod normal;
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
