//! The batch entry point: (experiment, epochs, genomes) -> per-genome
//! outcomes and fitness (SPEC §6). Every genome sees the same prepared
//! epochs (mazes and noise tables, built once per batch: common random
//! numbers), and a genome's result depends only on itself, never on its
//! batch-mates or their order.

use serde::{Deserialize, Serialize};

use crate::controller::{Controller, ControllerError};
use crate::epoch::{run_epoch, EpochDesc, EpochError, EpochOutcome, PreparedEpoch};
use crate::experiment::Experiment;
use crate::fitness::mean_fitness;
use crate::genome::Genome;
use crate::lockstep::{
    build_lanes, evaluate_esn_batch, evaluate_lockstep, evaluate_neat_batch, Isa,
};
use crate::spec::ExperimentSpec;

/// One genome's evaluation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GenomeEval {
    /// One outcome per epoch, in the epochs' order.
    pub outcomes: Vec<EpochOutcome>,
    /// The mean raw fitness over the epochs (spec's fitness kind).
    pub fitness: f64,
}

/// Why a batch could not be evaluated. Nothing is evaluated when any genome
/// or epoch is bad.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EvalError {
    /// Genome `index` of the batch cannot be built into a controller.
    #[error("genome {index}: {source}")]
    Genome {
        index: usize,
        #[source]
        source: ControllerError,
    },
    /// An epoch description is invalid.
    #[error(transparent)]
    Epoch(#[from] EpochError),
    /// A batch needs at least one epoch.
    #[error("a batch needs at least one epoch, got none")]
    NoEpochs,
}

/// Evaluate `genomes` on `epochs`. Validates every genome (building its
/// controller) and every epoch before simulating anything.
pub fn evaluate_batch(
    exp: &Experiment,
    epochs: &[EpochDesc],
    genomes: &[Genome],
) -> Result<Vec<GenomeEval>, EvalError> {
    if epochs.is_empty() {
        return Err(EvalError::NoEpochs);
    }
    let prepared = PreparedEpoch::all(exp.spec(), epochs)?;
    evaluate_prepared(exp, &prepared, genomes)
}

/// How many genomes each task of a parallel evaluation over `threads`
/// threads should take: all of them on one thread; else about two tasks per
/// thread, so that the lanes of a task are shared by several genomes (see
/// [`crate::lockstep::evaluate_esn_batch`]) while the threads stay balanced.
/// Results do not depend on it.
pub fn parallel_chunk(genomes: usize, threads: usize) -> usize {
    if threads <= 1 {
        genomes.max(1)
    } else {
        genomes.div_ceil(2 * threads).max(1)
    }
}

/// [`evaluate_batch`] on epochs already prepared (so a caller that splits
/// one generation into several batches can build the noise tables once).
pub fn evaluate_prepared(
    exp: &Experiment,
    prepared: &[PreparedEpoch],
    genomes: &[Genome],
) -> Result<Vec<GenomeEval>, EvalError> {
    if prepared.is_empty() {
        return Err(EvalError::NoEpochs);
    }
    let spec = exp.spec();
    for (i, e) in prepared.iter().enumerate() {
        e.check_steps(spec, i)?;
    }
    if genomes.is_empty() {
        return Ok(Vec::new());
    }
    // The fast path (bitwise the same outcomes as `evaluate_controller`, see
    // `crate::lockstep`).
    let lane_ctx = exp.lane_context();
    let isa = Isa::detect();
    // ESN genomes share the lanes: an epoch whose robot froze hands its
    // lane to the next (genome, epoch) of the batch.
    if let Some(r) = evaluate_esn_batch(spec, exp.context(), lane_ctx, prepared, genomes, isa) {
        return r.map_err(|(index, source)| EvalError::Genome { index, source });
    }
    // NEAT networks run four (AVX-512) or two at a time, their node updates
    // interleaved.
    if let Some(r) = evaluate_neat_batch(spec, exp.context(), lane_ctx, prepared, genomes, isa) {
        return r.map_err(|(index, source)| EvalError::Genome { index, source });
    }
    let mut controllers = genomes
        .iter()
        .enumerate()
        .map(|(index, g)| {
            build_lanes(&spec.controller, exp.context(), lane_ctx, g, isa)
                .map_err(|source| EvalError::Genome { index, source })
        })
        .collect::<Result<Vec<_>, _>>()?;
    Ok(controllers
        .iter_mut()
        .map(|c| evaluate_lockstep(spec, prepared, c.as_mut()))
        .collect())
}

/// [`evaluate_prepared`] in parallel on the current rayon pool (the
/// caller's, when called inside [`rayon::ThreadPool::install`]): a few
/// genomes per task ([`parallel_chunk`]), results in genome order. A
/// genome's result depends only on itself, so this gives the serial
/// results bit for bit; an invalid genome is reported by its index in
/// `genomes`, the first one of its task (every task is evaluated). The one
/// parallel evaluation of the master's in-process pool and of the worker.
pub fn evaluate_prepared_parallel(
    exp: &Experiment,
    prepared: &[PreparedEpoch],
    genomes: &[Genome],
) -> Result<Vec<GenomeEval>, EvalError> {
    use rayon::prelude::*;
    let chunk = parallel_chunk(genomes.len(), rayon::current_num_threads());
    let per_task: Vec<Result<Vec<GenomeEval>, EvalError>> = genomes
        .par_chunks(chunk)
        .with_max_len(1)
        .enumerate()
        .map(|(c, gs)| {
            evaluate_prepared(exp, prepared, gs).map_err(|e| match e {
                EvalError::Genome { index, source } => EvalError::Genome {
                    index: c * chunk + index,
                    source,
                },
                other => other,
            })
        })
        .collect();
    let mut out = Vec::with_capacity(genomes.len());
    for r in per_task {
        out.extend(r?);
    }
    Ok(out)
}

/// One controller through all `prepared` epochs, in order (reset before
/// each): the reference path. [`evaluate_batch`] runs the lockstep fast path
/// instead ([`crate::lockstep::evaluate_lockstep`], bitwise the same
/// results).
pub fn evaluate_controller(
    spec: &ExperimentSpec,
    prepared: &[PreparedEpoch],
    controller: &mut dyn Controller,
) -> GenomeEval {
    let outcomes: Vec<EpochOutcome> = prepared
        .iter()
        .map(|e| run_epoch(spec, e, controller, None))
        .collect();
    let fitness = mean_fitness(spec.fitness.kind, &outcomes);
    GenomeEval { outcomes, fitness }
}
