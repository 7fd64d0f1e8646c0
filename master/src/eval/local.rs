//! The in-process evaluator: a rayon pool over the genomes.

use std::time::{Duration, Instant};

use common::GenomeEval;
use rayon::prelude::*;

use super::{EvalError, EvalJob, Evaluator, WorkerStats};

/// Evaluates in this process on a dedicated rayon pool (all cores by
/// default). Results in genome order; bit-identical to the farm's.
#[derive(Debug)]
pub struct LocalPool {
    pool: rayon::ThreadPool,
    threads: usize,
    stats: WorkerStats,
    busy: Duration,
}

impl LocalPool {
    /// A pool of `threads` threads (`None`: the available cores).
    pub fn new(threads: Option<usize>) -> Result<Self, EvalError> {
        let threads = Self::resolve_threads(threads)?;
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .thread_name(|i| format!("local-eval-{i}"))
            .build()
            .map_err(|e| EvalError::Start(e.to_string()))?;
        Ok(Self {
            pool,
            threads,
            stats: WorkerStats {
                worker: "local".into(),
                state: "ready".into(),
                ..Default::default()
            },
            busy: Duration::ZERO,
        })
    }

    /// The threads `--threads` asks for: `None` is the available cores,
    /// `0` is refused.
    pub fn resolve_threads(threads: Option<usize>) -> Result<usize, EvalError> {
        match threads {
            Some(0) => Err(EvalError::Config("--threads must be at least 1".into())),
            Some(n) => Ok(n),
            None => Ok(std::thread::available_parallelism().map_or(1, |n| n.get())),
        }
    }

    /// Threads of the pool.
    pub fn threads(&self) -> usize {
        self.threads
    }
}

/// Evaluate `job` on the current rayon pool, a few genomes per task
/// ([`common::eval::parallel_chunk`]), results in genome order. The epochs
/// are prepared once for the whole job, in parallel (each is a function of
/// its description alone, so this changes nothing but the time; an invalid
/// epoch is reported as [`common::PreparedEpoch::all`] would, the first
/// one).
pub(crate) fn evaluate_in_pool(job: &EvalJob) -> Result<Vec<GenomeEval>, EvalError> {
    let exp = &*job.experiment;
    if job.epochs.is_empty() {
        return Err(common::EvalError::NoEpochs.into());
    }
    let each: Vec<_> = job
        .epochs
        .par_iter()
        .enumerate()
        .map(|(i, d)| common::PreparedEpoch::new(exp.spec(), d, i))
        .collect();
    let prepared = each
        .into_iter()
        .collect::<Result<Vec<_>, _>>()
        .map_err(common::EvalError::from)?;
    let chunk = common::eval::parallel_chunk(job.genomes.len(), rayon::current_num_threads());
    let per_genome: Vec<Result<Vec<GenomeEval>, common::EvalError>> = job
        .genomes
        .par_chunks(chunk)
        .with_max_len(1)
        .enumerate()
        .map(|(c, gs)| {
            common::eval::evaluate_prepared(exp, &prepared, gs).map_err(|e| match e {
                common::EvalError::Genome { index, source } => common::EvalError::Genome {
                    index: c * chunk + index,
                    source,
                },
                other => other,
            })
        })
        .collect();
    let mut out = Vec::with_capacity(job.genomes.len());
    for r in per_genome {
        out.extend(r?);
    }
    Ok(out)
}

impl Evaluator for LocalPool {
    fn evaluate(&mut self, job: &EvalJob) -> Result<Vec<GenomeEval>, EvalError> {
        let _span = tracing::info_span!(
            "generation",
            generation = job.generation,
            genomes = job.genomes.len()
        )
        .entered();
        let start = Instant::now();
        let out = self.pool.install(|| evaluate_in_pool(job))?;
        self.busy += start.elapsed();
        self.stats.batches += 1;
        self.stats.evaluations += out.len() as u64;
        self.stats.mean_latency = self.busy / u32::try_from(self.stats.batches).unwrap_or(u32::MAX);
        Ok(out)
    }

    fn stats(&self) -> Vec<WorkerStats> {
        vec![self.stats.clone()]
    }

    fn describe(&self) -> String {
        format!("in-process, {} threads", self.threads)
    }
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use common::epoch::epochs;
    use common::{evaluate_batch, EpochDesc, Experiment, ExperimentSpec, Genome};

    use super::*;

    fn job(bad: &[(usize, f64)]) -> EvalJob {
        let mut spec = ExperimentSpec::default();
        spec.epoch.steps = 40;
        let exp = Experiment::new(spec, 3).expect("valid experiment");
        let mut descs = epochs(exp.spec(), 3, "t", 0, 16);
        for &(i, d) in bad {
            descs[i].d = d;
        }
        let n = exp.spec().controller.genome_len().expect("dense genome");
        let genomes = (0..5)
            .map(|g| {
                Genome::Dense(
                    (0..n)
                        .map(|i| ((i * 7 + g * 3) % 11) as f64 * 0.1 - 0.5)
                        .collect(),
                )
            })
            .collect();
        EvalJob {
            experiment: Arc::new(exp),
            epochs: Arc::<[EpochDesc]>::from(descs),
            genomes,
            generation: 0,
            next_epochs: None,
        }
    }

    #[test]
    fn parallel_preparation_gives_the_serial_results() {
        let job = job(&[]);
        let want = evaluate_batch(&job.experiment, &job.epochs, &job.genomes).expect("serial");
        for threads in [1, 2, 3] {
            let got = LocalPool::new(Some(threads))
                .expect("pool")
                .evaluate(&job)
                .expect("pool evaluation");
            assert_eq!(got, want, "{threads} threads");
        }
    }

    #[test]
    fn the_first_invalid_epoch_is_the_one_reported() {
        let job = job(&[(11, -1.0), (3, f64::NAN), (14, 0.0)]);
        let serial = evaluate_batch(&job.experiment, &job.epochs, &job.genomes)
            .expect_err("invalid epochs")
            .to_string();
        assert!(serial.contains("epoch 3"), "{serial}");
        for _ in 0..20 {
            let got = LocalPool::new(Some(2))
                .expect("pool")
                .evaluate(&job)
                .expect_err("invalid epochs");
            assert_eq!(got.to_string(), serial);
        }
    }
}
