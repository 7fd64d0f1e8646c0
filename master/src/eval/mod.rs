//! The evaluator seam: the one interface the generation loop calls to turn
//! a generation's genomes into results, and its two implementations.
//!
//! - [`LocalPool`]: in-process, on a rayon pool using all cores by default
//!   (the embedded default when no `--workers` is given).
//! - [`Farm`]: the gRPC cluster (`--workers host:port,...`): batches sized
//!   from measured throughput, retries, tail duplication, re-admission.
//!
//! Both return results in genome order and are bit-identical: a genome's
//! result depends only on (experiment, epochs, genome), never on which
//! worker, which batch or which order (DESIGN, "Determinism").
//!
//! ```no_run
//! use std::sync::Arc;
//! use master::eval::{EvalJob, Evaluator, LocalPool};
//! # fn demo(experiment: Arc<common::Experiment>, epochs: Arc<[common::EpochDesc]>,
//! #         genomes: Vec<common::Genome>) -> Result<(), master::eval::EvalError> {
//! let mut pool = LocalPool::new(None)?;
//! let job = EvalJob { experiment, epochs, genomes, generation: 0, next_epochs: None };
//! let results = pool.evaluate(&job)?; // results[i] is job.genomes[i]
//! # Ok(()) }
//! ```

mod farm;
mod local;
mod tls_check;

use std::sync::Arc;
use std::time::Duration;

use common::{EpochDesc, Experiment, Genome, GenomeEval};

pub use farm::{Farm, FarmConfig};
pub use local::LocalPool;

/// One generation's work (or a test evaluation): every genome on every
/// epoch of the same experiment.
#[derive(Debug, Clone)]
pub struct EvalJob {
    /// The run's experiment (shared; the farm sends it to each worker once
    /// and names it by content hash afterwards).
    pub experiment: Arc<Experiment>,
    /// The epochs, the same for every genome (common random numbers).
    pub epochs: Arc<[EpochDesc]>,
    /// The genomes, in the order results come back.
    pub genomes: Vec<Genome>,
    /// The generation, for logs and tracing spans (no effect on results).
    pub generation: u64,
    /// The epochs of the job expected next (the next generation's), when
    /// known: a farm's workers prepare them once they have answered this
    /// job, while the optimiser runs. A hint, with no effect on results.
    pub next_epochs: Option<Arc<[EpochDesc]>>,
}

/// Why a job could not be evaluated.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// The job itself is invalid (a bad genome or epoch); names the genome.
    #[error(transparent)]
    Invalid(#[from] common::EvalError),
    /// The job is invalid as the wire conversion sees it (names the field).
    #[error("invalid job: {0}")]
    InvalidJob(#[from] proto::convert::ConvertError),
    /// A configuration that cannot work (names the option).
    #[error("{0}")]
    Config(String),
    /// The evaluator could not start (runtime, thread pool).
    #[error("cannot start the evaluator: {0}")]
    Start(String),
    /// No worker could serve for the configured wait.
    #[error("no worker could serve for {waited:?} (--worker-wait): {detail}")]
    NoWorkers {
        /// How long the farm waited.
        waited: Duration,
        /// Every worker's last state or error.
        detail: String,
    },
    /// Every worker refused a batch (e.g. all of them rejected the request
    /// as invalid): a bug or a version skew, not a transient failure.
    #[error("batch of genomes {first}..{end} was rejected {attempts} times; last by {worker}: {message}")]
    Rejected {
        /// First genome of the batch (index in the job).
        first: usize,
        /// One past its last genome.
        end: usize,
        /// How many attempts were rejected.
        attempts: u32,
        /// The last worker that rejected it.
        worker: String,
        /// Its message.
        message: String,
    },
    /// Two evaluations of the same genome differed: determinism is broken
    /// (a worker with a different build, or a bug). Never ignored.
    #[error("non-deterministic results for genome {genome} (generation {generation}): {first_worker} and {second_worker} disagree ({what})")]
    Nondeterministic {
        /// Index of the genome in its job.
        genome: usize,
        /// The job's generation.
        generation: u64,
        /// Who answered first.
        first_worker: String,
        /// Who answered second.
        second_worker: String,
        /// Which value differed.
        what: String,
    },
}

/// Per-worker counters (the in-process pool reports itself as one worker).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct WorkerStats {
    /// The worker's name as configured (`host:port`) and the address it
    /// resolved to (`10.0.0.3:50051`), or `local`.
    pub worker: String,
    /// Its state now (`ready`, `backoff`, `refused: ...`, `gone`).
    pub state: String,
    /// Batches answered (first answers and duplicates).
    pub batches: u64,
    /// Genome evaluations answered.
    pub evaluations: u64,
    /// Failed or timed-out requests.
    pub failures: u64,
    /// Batches it ran that had failed elsewhere first.
    pub retries: u64,
    /// Tail duplicates it ran.
    pub duplicates: u64,
    /// Mean latency of its answered batches.
    pub mean_latency: Duration,
}

impl std::fmt::Display for WorkerStats {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{}: {} batches, {} evaluations, {} failures, {} retries, {} duplicates, mean latency {:.1} ms ({})",
            self.worker,
            self.batches,
            self.evaluations,
            self.failures,
            self.retries,
            self.duplicates,
            self.mean_latency.as_secs_f64() * 1e3,
            self.state
        )
    }
}

/// What the generation loop calls. Implementations return one
/// [`GenomeEval`] per genome, in genome order, bit-identical across
/// implementations.
pub trait Evaluator {
    /// Evaluate every genome of `job` on its epochs.
    fn evaluate(&mut self, job: &EvalJob) -> Result<Vec<GenomeEval>, EvalError>;
    /// Per-worker counters so far (for the end-of-run summary and progress).
    fn stats(&self) -> Vec<WorkerStats>;
    /// One line saying what this evaluator is (`in-process, 2 threads`).
    fn describe(&self) -> String;
    /// Run `body`, a loop that calls [`Evaluator::evaluate`] between its
    /// optimiser's steps, on the thread this evaluator wants it on: the
    /// farm, on the caller's; [`LocalPool`], on one of its own threads, so
    /// that the optimiser's thread is one of the pool's, not one more to
    /// put to sleep and wake at every generation (and to share the cores
    /// with the pool while epochs are prepared ahead). Calling
    /// [`Evaluator::evaluate`] without it gives the same results.
    fn drive(&mut self, body: &mut (dyn FnMut(&mut dyn Evaluator) + Send));
}

/// Compare two evaluations of one genome bit for bit (`-0.0 != 0.0`);
/// `None` if identical, else which value differs.
pub fn bitwise_difference(a: &GenomeEval, b: &GenomeEval) -> Option<String> {
    if a.fitness.to_bits() != b.fitness.to_bits() {
        return Some(format!("fitness {:e} vs {:e}", a.fitness, b.fitness));
    }
    if a.outcomes.len() != b.outcomes.len() {
        return Some(format!(
            "{} vs {} outcomes",
            a.outcomes.len(),
            b.outcomes.len()
        ));
    }
    for (k, (x, y)) in a.outcomes.iter().zip(&b.outcomes).enumerate() {
        let pairs = [
            ("min_d2_target", x.min_d2_target, y.min_d2_target),
            ("min_d2_entry", x.min_d2_entry, y.min_d2_entry),
            ("mean_d2_target", x.mean_d2_target, y.mean_d2_target),
        ];
        for (name, u, v) in pairs {
            if u.to_bits() != v.to_bits() {
                return Some(format!("outcomes[{k}].{name} {u:e} vs {v:e}"));
            }
        }
        if (x.reached_at, x.stayed, x.direct, x.collided_at)
            != (y.reached_at, y.stayed, y.direct, y.collided_at)
        {
            return Some(format!("outcomes[{k}] events {x:?} vs {y:?}"));
        }
    }
    None
}
