//! The batch entry point: (experiment, epochs, genomes) -> per-genome
//! outcomes and fitness (SPEC §6). Every genome sees the same prepared
//! epochs (mazes and noise tables, built once per batch: common random
//! numbers), and a genome's result depends only on itself, never on its
//! batch-mates or their order.

use serde::{Deserialize, Serialize};

use crate::controller::{Controller, ControllerError, ControllerSpec};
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

/// How a parallel evaluation over `threads` threads cuts a job of
/// `genomes` genomes and `epochs` epochs into tasks: `(genomes, epochs)`
/// per task, each task a block of consecutive genomes on a block of
/// consecutive epochs. Results do not depend on it.
///
/// - One thread: one task, the whole job.
/// - NEAT: about two tasks per thread, each a few genomes on every epoch. A
///   NEAT genome is compiled into its network once per task (about 9 µs for
///   50 hidden nodes), and its populations are large, so its tasks keep
///   every epoch.
/// - ESN and MLP: about one task per thread, each on a block of epochs, as
///   few blocks of genomes as there must be for every thread to have one
///   (none with 16 epochs and up to 16 threads). A generation of CMA-ES is
///   small (19 genomes for ESN-100), so two tasks of a few genomes each per
///   thread left one thread idle while the other ran a whole task of other
///   genomes (the slower ones, or the unlucky ones); every genome's part of
///   each task now balances the threads, and the pooled lanes (see
///   [`crate::lockstep::evaluate_esn_batch`]) run one batch's end, where
///   lanes idle, per thread instead of two (measured in
///   `docs/performance.md`, "a job's threads split by epochs").
pub fn parallel_split(
    spec: &ExperimentSpec,
    genomes: usize,
    epochs: usize,
    threads: usize,
) -> (usize, usize) {
    let (genomes, epochs) = (genomes.max(1), epochs.max(1));
    if threads <= 1 {
        return (genomes, epochs);
    }
    if matches!(spec.controller, ControllerSpec::Neat(_)) {
        return (genomes.div_ceil(2 * threads).max(1), epochs);
    }
    let per_part = epochs.div_ceil(threads.min(epochs));
    let parts = epochs.div_ceil(per_part);
    let genome_blocks = threads.div_ceil(parts);
    (genomes.div_ceil(genome_blocks).max(1), per_part)
}

/// [`evaluate_batch`] on epochs already prepared (so a caller that splits
/// one generation into several batches can build the noise tables once).
pub fn evaluate_prepared(
    exp: &Experiment,
    prepared: &[PreparedEpoch],
    genomes: &[Genome],
) -> Result<Vec<GenomeEval>, EvalError> {
    check_epochs(exp.spec(), prepared)?;
    evaluate_checked(exp, prepared, genomes)
}

/// At least one epoch, each prepared for `spec`'s steps (the first that
/// is not reported by its index in `prepared`).
/// `iter.collect::<Result<Vec<_>, _>>()` in one allocation of the
/// iterator's length: a `collect` into a `Result` cannot know the length
/// and grows the vector by doubling, and these run on every task of every
/// generation, on both threads at once (each regrowth then waits on the
/// allocator's lock as often as not).
pub(crate) fn try_collect_exact<T, E>(
    iter: impl ExactSizeIterator<Item = Result<T, E>>,
) -> Result<Vec<T>, E> {
    let mut out = Vec::with_capacity(iter.len());
    for item in iter {
        out.push(item?);
    }
    Ok(out)
}

fn check_epochs(spec: &ExperimentSpec, prepared: &[PreparedEpoch]) -> Result<(), EvalError> {
    if prepared.is_empty() {
        return Err(EvalError::NoEpochs);
    }
    for (i, e) in prepared.iter().enumerate() {
        e.check_steps(spec, i)?;
    }
    Ok(())
}

/// [`evaluate_prepared`] on epochs [`check_epochs`] has passed.
fn evaluate_checked(
    exp: &Experiment,
    prepared: &[PreparedEpoch],
    genomes: &[Genome],
) -> Result<Vec<GenomeEval>, EvalError> {
    let spec = exp.spec();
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
    let mut controllers = try_collect_exact(genomes.iter().enumerate().map(|(index, g)| {
        build_lanes(&spec.controller, exp.context(), lane_ctx, g, isa)
            .map_err(|source| EvalError::Genome { index, source })
    }))?;
    Ok(controllers
        .iter_mut()
        .map(|c| evaluate_lockstep(spec, prepared, c.as_mut()))
        .collect())
}

/// [`evaluate_prepared`] in parallel on the current rayon pool (the
/// caller's, when called inside [`rayon::ThreadPool::install`]), in tasks
/// of [`parallel_split`]'s shape; results in genome order, each genome's
/// outcomes in epoch order and its fitness their mean, as
/// [`evaluate_prepared`] computes it. An epoch's outcome depends only on
/// the genome and the epoch, never on the task's other genomes or epochs,
/// so this gives the serial results bit for bit. An invalid genome is
/// reported by its index in `genomes` (the first of the first task that
/// holds one: every task is evaluated). The one parallel evaluation of the
/// master's in-process pool and of the worker.
pub fn evaluate_prepared_parallel(
    exp: &Experiment,
    prepared: &[PreparedEpoch],
    genomes: &[Genome],
) -> Result<Vec<GenomeEval>, EvalError> {
    evaluate_prepared_parallel_then(exp, prepared, genomes, &|| {})
}

/// [`evaluate_prepared_parallel`], calling `early` once a thread of the
/// pool other than the caller's has no task left to take while others
/// still run (a job spawned there runs next on that thread, instead of it
/// going to sleep until the caller is back): at most once per call, never
/// on the caller's thread, and not at all when the caller's thread is the
/// first to run out. It changes no result.
pub fn evaluate_prepared_parallel_then(
    exp: &Experiment,
    prepared: &[PreparedEpoch],
    genomes: &[Genome],
    early: &(dyn Fn() + Sync),
) -> Result<Vec<GenomeEval>, EvalError> {
    use rayon::prelude::*;
    use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
    let threads = rayon::current_num_threads();
    let spec = exp.spec();
    // Checked once, with their own indices (a task sees a block of them).
    check_epochs(spec, prepared)?;
    let (g_block, e_block) = parallel_split(spec, genomes.len(), prepared.len(), threads);
    if genomes.is_empty() || (g_block >= genomes.len() && e_block >= prepared.len()) {
        return evaluate_checked(exp, prepared, genomes);
    }
    let tasks: Vec<(usize, usize)> = (0..genomes.len().div_ceil(g_block))
        .flat_map(|g| (0..prepared.len().div_ceil(e_block)).map(move |e| (g, e)))
        .collect();
    let block = |g: usize, e: usize| {
        let gs = g * g_block..((g + 1) * g_block).min(genomes.len());
        let es = e * e_block..((e + 1) * e_block).min(prepared.len());
        (gs, es)
    };
    let caller = rayon::current_thread_index();
    let (started, finished, called) = (
        AtomicUsize::new(0),
        AtomicUsize::new(0),
        AtomicBool::new(false),
    );
    let per_task: Vec<Result<Vec<GenomeEval>, EvalError>> = tasks
        .par_iter()
        .with_max_len(1)
        .map(|&(g, e)| {
            started.fetch_add(1, Ordering::SeqCst);
            let (gs, es) = block(g, e);
            let r = evaluate_checked(exp, &prepared[es], &genomes[gs]).map_err(|err| match err {
                EvalError::Genome { index, source } => EvalError::Genome {
                    index: g * g_block + index,
                    source,
                },
                other => other,
            });
            // Every task started and another still running: this thread
            // takes no more of this evaluation.
            let done = finished.fetch_add(1, Ordering::SeqCst) + 1;
            if started.load(Ordering::SeqCst) == tasks.len()
                && done < tasks.len()
                && rayon::current_thread_index() != caller
                && !called.swap(true, Ordering::SeqCst)
            {
                early();
            }
            r
        })
        .collect();
    let mut out: Vec<GenomeEval> = genomes
        .iter()
        .map(|_| GenomeEval {
            outcomes: Vec::with_capacity(prepared.len()),
            fitness: 0.0,
        })
        .collect();
    // Tasks are in (genome block, epoch block) order, so each genome's
    // outcomes arrive in epoch order.
    for (&(g, _), r) in tasks.iter().zip(per_task) {
        for (k, ev) in r?.into_iter().enumerate() {
            out[g * g_block + k].outcomes.extend(ev.outcomes);
        }
    }
    for ev in &mut out {
        ev.fitness = mean_fitness(spec.fitness.kind, &ev.outcomes);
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
