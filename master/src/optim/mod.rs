//! The optimiser interface that the generation loop drives.
//!
//! Optimisers never own evaluation: the loop calls [`Optimizer::ask`] for a
//! generation of candidates, evaluates them however it likes (in-process or on
//! a cluster, in any order), and hands the fitness back with
//! [`Optimizer::tell`]. Fitness is always *minimised* here; NEAT converts to
//! its own maximised `1/(1+F)` internally.
//!
//! Ties: every [`Scored`] carries a `tie_break` key. Among candidates of equal
//! fitness, the one with the lower key ranks first. Without the Vickrey option
//! the loop passes the candidate's position in the generation, so ranking is
//! deterministic; with it, [`vickrey`] draws the keys from its seeded
//! generator so that candidates tied at the threshold are ranked uniformly at
//! random.

use serde::{Deserialize, Serialize};

pub mod cma;
pub mod vickrey;

pub mod neat;

/// Identifies a candidate within a run: unique across generations.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct CandidateId(pub u64);

/// A candidate genome handed out by [`Optimizer::ask`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Candidate {
    pub id: CandidateId,
    pub genome: common::Genome,
}

/// The fitness of one candidate as the optimiser is told it (minimised).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Scored {
    pub id: CandidateId,
    /// The (possibly Vickrey-thresholded) fitness; must be finite.
    pub fitness: f64,
    /// Lower ranks first among equal `fitness`.
    pub tie_break: u64,
}

/// Why an optimiser stopped, by name (pycma's names where they exist).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum StopReason {
    /// The evaluation budget is spent.
    MaxEvals,
    /// The target fitness was reached.
    TargetFitness,
    TolFun,
    TolX,
    ConditionCov,
    Stagnation,
    /// Any other optimiser-specific reason, named.
    Other(String),
}

/// Errors from `ask`/`tell`: bad input is refused, never silently replaced.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum OptimError {
    #[error("tell called without a pending ask")]
    NoPendingAsk,
    #[error("ask called while {pending} candidates of the last ask are still untold")]
    AskPending { pending: usize },
    #[error("tell got {got} results but the generation has {expected} candidates")]
    WrongCount { got: usize, expected: usize },
    #[error("tell got a result for unknown candidate {0:?}")]
    UnknownCandidate(CandidateId),
    #[error("tell got two results for candidate {0:?}")]
    DuplicateCandidate(CandidateId),
    #[error("candidate {id:?} has non-finite fitness {value}")]
    NonFiniteFitness { id: CandidateId, value: f64 },
    #[error("invalid optimiser option `{field}`: {message}")]
    InvalidOption { field: String, message: String },
    #[error("candidate {id:?} has fitness {value}, outside the optimiser's domain: {domain}")]
    FitnessOutOfDomain {
        id: CandidateId,
        value: f64,
        domain: String,
    },
}

/// What the generation loop drives. Implemented by CMA-ES and NEAT.
pub trait Optimizer {
    /// Candidates of the next generation. Calling `ask` again before `tell`
    /// is an error ([`OptimError::AskPending`]).
    fn ask(&mut self) -> Result<Vec<Candidate>, OptimError>;
    /// The fitness of every candidate of the last `ask`, in any order.
    fn tell(&mut self, scored: &[Scored]) -> Result<(), OptimError>;
    /// `Some` once the optimiser has met one of its stop conditions.
    fn stop(&self) -> Option<StopReason>;
    /// Completed generations (number of successful `tell`s).
    fn generation(&self) -> u64;
    /// Evaluations told so far.
    fn evaluations(&self) -> u64;
}
