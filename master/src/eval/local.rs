//! The in-process evaluator: a rayon pool over the genomes.

use std::sync::{mpsc, Arc, Mutex};
use std::time::{Duration, Instant};

use common::eval::evaluate_prepared_parallel_then;
use common::{EpochDesc, Experiment, GenomeEval, PreparedEpoch};
use rayon::prelude::*;

use super::{EvalError, EvalJob, Evaluator, WorkerStats};

/// Evaluates in this process on a dedicated rayon pool (all cores by
/// default). Results in genome order; bit-identical to the farm's.
#[derive(Debug)]
pub struct LocalPool {
    pool: Arc<rayon::ThreadPool>,
    threads: usize,
    stats: WorkerStats,
    busy: Duration,
    /// The last job's `next_epochs`, being prepared on the pool.
    ahead: Option<Ahead>,
    /// Jobs that found their epochs prepared ahead.
    used_ahead: u64,
    /// Sets of prepared epochs no job uses any more (at most two: the one
    /// a job evaluates and the next one's, prepared meanwhile, take turns),
    /// whose memory a preparation rebuilds its epochs in.
    spares: Vec<Vec<PreparedEpoch>>,
}

/// A job's `next_epochs`, to be prepared once: as soon as a pool thread
/// runs out of the job's evaluation (see
/// [`common::eval::evaluate_prepared_parallel_then`]) or else when the job
/// is done.
type PendingAhead = Mutex<
    Option<(
        AheadResult,
        Arc<Experiment>,
        Arc<[EpochDesc]>,
        Vec<PreparedEpoch>,
    )>,
>;

type AheadResult = mpsc::Sender<Result<Vec<PreparedEpoch>, EvalError>>;

/// Start `pending`'s preparation on `pool`, unless it was started already.
fn start_ahead(pool: &rayon::ThreadPool, pending: &PendingAhead) {
    let taken = pending.lock().unwrap_or_else(|p| p.into_inner()).take();
    if let Some((tx, exp, epochs, spare)) = taken {
        pool.spawn(move || {
            // The receiver is gone only if the pool was dropped.
            let _ = tx.send(prepare_in_pool(&exp, &epochs, spare));
        });
    }
}

/// Epochs prepared on the pool while the optimiser runs (a job's
/// `next_epochs` hint), for the next job if it has them.
#[derive(Debug)]
struct Ahead {
    experiment: Arc<Experiment>,
    epochs: Arc<[EpochDesc]>,
    done: mpsc::Receiver<Result<Vec<PreparedEpoch>, EvalError>>,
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
        let pool = Arc::new(pool);
        Ok(Self {
            pool,
            threads,
            stats: WorkerStats {
                worker: "local".into(),
                state: "ready".into(),
                ..Default::default()
            },
            busy: Duration::ZERO,
            ahead: None,
            used_ahead: 0,
            spares: Vec::new(),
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

    /// Jobs so far whose epochs were prepared ahead, from the job before's
    /// `next_epochs`.
    pub fn jobs_prepared_ahead(&self) -> u64 {
        self.used_ahead
    }

    /// The preparation of `job.next_epochs`, to run on the pool's threads
    /// while the optimiser runs on the caller's ([`start_ahead`]), and
    /// where the next job finds it; the next job uses them if it has those
    /// epochs, and otherwise prepares its own.
    fn pending_ahead(&mut self, job: &EvalJob) -> Option<(PendingAhead, Ahead)> {
        let next = job.next_epochs.as_ref()?;
        let (tx, done) = mpsc::channel();
        let spare = self.take_spare();
        let pending = Mutex::new(Some((tx, job.experiment.clone(), next.clone(), spare)));
        let ahead = Ahead {
            experiment: job.experiment.clone(),
            epochs: next.clone(),
            done,
        };
        Some((pending, ahead))
    }

    /// A set of epochs to rebuild in place (empty when none is spare).
    fn take_spare(&mut self) -> Vec<PreparedEpoch> {
        self.spares.pop().unwrap_or_default()
    }

    /// Keep `set` for a later preparation to rebuild (two at most).
    fn keep_spare(&mut self, set: Vec<PreparedEpoch>) {
        if self.spares.len() < 2 {
            self.spares.push(set);
        }
    }

    /// The epochs being prepared ahead, once they are. From outside the
    /// pool, a plain wait. From one of its threads (under
    /// [`Evaluator::drive`]) the preparation may still sit in this thread's
    /// own queue (with one thread, always): run the pool's pending work
    /// until nothing is left to run here, and only then wait, for the
    /// thread that took it.
    fn wait_ahead(
        &self,
        done: &mpsc::Receiver<Result<Vec<PreparedEpoch>, EvalError>>,
    ) -> Option<Result<Vec<PreparedEpoch>, EvalError>> {
        if self.pool.current_thread_index().is_none() {
            return done.recv().ok();
        }
        loop {
            match done.try_recv() {
                Ok(r) => return Some(r),
                Err(mpsc::TryRecvError::Disconnected) => return None,
                Err(mpsc::TryRecvError::Empty) => {
                    if rayon::yield_now() != Some(rayon::Yield::Executed) {
                        return spin_then_recv(done);
                    }
                }
            }
        }
    }
}

/// How long a pool thread with nothing left to run spins on the epochs
/// prepared ahead before it sleeps: what is left then is the other thread's
/// last epoch or two (each some microseconds), and putting a virtual
/// machine's core to sleep and waking it costs more than that.
const AHEAD_SPIN: Duration = Duration::from_micros(50);

/// `done.recv()`, after polling it for up to [`AHEAD_SPIN`].
fn spin_then_recv<T>(done: &mpsc::Receiver<T>) -> Option<T> {
    let start = Instant::now();
    while start.elapsed() < AHEAD_SPIN {
        match done.try_recv() {
            Ok(r) => return Some(r),
            Err(mpsc::TryRecvError::Disconnected) => return None,
            Err(mpsc::TryRecvError::Empty) => {
                for _ in 0..64 {
                    std::hint::spin_loop();
                }
            }
        }
    }
    done.recv().ok()
}

/// Prepare `epochs` on the current rayon pool, in parallel (each is a
/// function of its description alone, so this changes nothing but the
/// time; an invalid epoch is reported as [`common::PreparedEpoch::all`]
/// would, the first one), rebuilding the epochs of `spare` in place
/// ([`PreparedEpoch::rebuild`], equal to a new one) as far as they go.
fn prepare_in_pool(
    exp: &Experiment,
    epochs: &[EpochDesc],
    spare: Vec<PreparedEpoch>,
) -> Result<Vec<PreparedEpoch>, EvalError> {
    if epochs.is_empty() {
        return Err(common::EvalError::NoEpochs.into());
    }
    let mut slots: Vec<Option<PreparedEpoch>> = spare.into_iter().map(Some).collect();
    slots.resize_with(epochs.len(), || None);
    let each: Vec<Result<(), _>> = slots
        .par_iter_mut()
        .zip(epochs)
        .enumerate()
        .map(|(i, (slot, d))| match slot {
            Some(p) => p.rebuild(exp.spec(), d, i),
            None => PreparedEpoch::new(exp.spec(), d, i).map(|p| *slot = Some(p)),
        })
        .collect();
    if let Some(Err(e)) = each.into_iter().find(Result::is_err) {
        return Err(common::EvalError::from(e).into());
    }
    Ok(slots
        .into_iter()
        .map(|p| p.expect("every slot filled"))
        .collect())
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
        // The epochs prepared ahead if the last job's hint named these
        // (waited for here, outside the pool), else prepared now. A hint
        // for another job (a test job in between) is kept for that one.
        let named = self.ahead.as_ref().is_some_and(|a| {
            Arc::ptr_eq(&a.experiment, &job.experiment) && *a.epochs == *job.epochs
        });
        let ahead = if named { self.ahead.take() } else { None };
        let prepared = match ahead.and_then(|a| self.wait_ahead(&a.done)) {
            Some(p) => {
                self.used_ahead += 1;
                p
            }
            None => {
                let spare = self.take_spare();
                self.pool
                    .install(|| prepare_in_pool(&job.experiment, &job.epochs, spare))
            }
        };
        let out = prepared.and_then(|p| {
            // The next job's epochs start as soon as a thread has nothing
            // left of this one (rather than sleep until the caller is
            // back), or else once it is done.
            let (pending, ahead) = self.pending_ahead(job).unzip();
            let pool = Arc::clone(&self.pool);
            let early = || {
                if let Some(pending) = &pending {
                    start_ahead(&pool, pending);
                }
            };
            let out = self
                .pool
                .install(|| {
                    evaluate_prepared_parallel_then(&job.experiment, &p, &job.genomes, &early)
                })
                .map_err(EvalError::from);
            self.keep_spare(p);
            if let (Some(pending), Some(ahead)) = (pending, ahead) {
                let started = pending.lock().unwrap_or_else(|p| p.into_inner()).is_none();
                if out.is_ok() || started {
                    start_ahead(&self.pool, &pending);
                    self.ahead = Some(ahead);
                }
            }
            out
        });
        let out = out?;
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

    fn drive(&mut self, body: &mut (dyn FnMut(&mut dyn Evaluator) + Send)) {
        let pool = Arc::clone(&self.pool);
        pool.install(|| body(self))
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

    /// Two jobs of one experiment on different epochs.
    fn two_jobs() -> (EvalJob, EvalJob) {
        let first = job(&[]);
        let mut second = job(&[]);
        second.epochs = epochs(first.experiment.spec(), 3, "t", 1, 16).into();
        second.experiment = first.experiment.clone();
        (first, second)
    }

    /// A job's results by the serial reference.
    fn want(j: &EvalJob) -> Vec<GenomeEval> {
        evaluate_batch(&j.experiment, &j.epochs, &j.genomes).expect("serial")
    }

    #[test]
    fn epochs_prepared_ahead_give_the_same_results_and_a_wrong_hint_is_ignored() {
        let (first, second) = two_jobs();
        for threads in [1, 2] {
            let mut pool = LocalPool::new(Some(threads)).expect("pool");
            // A right hint: the second job uses the epochs prepared ahead.
            let mut hinted = first.clone();
            hinted.next_epochs = Some(second.epochs.clone());
            assert_eq!(pool.evaluate(&hinted).expect("first"), want(&first));
            // A job in between with other epochs leaves the hint in place.
            let mut between = first.clone();
            between.genomes.truncate(1);
            assert_eq!(pool.evaluate(&between).expect("between"), want(&between));
            assert_eq!(pool.evaluate(&second).expect("second"), want(&second));
            assert_eq!(pool.jobs_prepared_ahead(), 1, "{threads} threads");
            // A wrong hint: the next job prepares its own epochs.
            let mut wrong = second.clone();
            wrong.next_epochs = Some(first.epochs.clone());
            let mut third = second.clone();
            third.epochs = epochs(first.experiment.spec(), 3, "t", 2, 16).into();
            assert_eq!(pool.evaluate(&wrong).expect("hinted"), want(&second));
            assert_eq!(pool.evaluate(&third).expect("third"), want(&third));
            assert_eq!(pool.jobs_prepared_ahead(), 1, "{threads} threads");
        }
    }

    #[test]
    fn a_driven_loop_runs_on_a_pool_thread_and_gets_the_same_results() {
        let (first, second) = two_jobs();
        let mut hinted = first.clone();
        hinted.next_epochs = Some(second.epochs.clone());
        // One thread is the case where the epochs prepared ahead can only
        // be prepared by the loop's own thread: it must not wait for them.
        for threads in [1, 2] {
            let (hinted, second) = (hinted.clone(), second.clone());
            let (tx, rx) = mpsc::channel();
            // On a thread of its own, so that a deadlock fails the test.
            std::thread::spawn(move || {
                let mut pool = LocalPool::new(Some(threads)).expect("pool");
                let mut seen = Vec::new();
                let mut results = Vec::new();
                pool.drive(&mut |ev| {
                    for j in [&hinted, &second, &hinted, &second] {
                        seen.push(rayon::current_thread_index());
                        results.push((ev.evaluate(j).expect("driven"), want(j)));
                    }
                });
                let _ = tx.send((seen, results, pool.jobs_prepared_ahead()));
            });
            let (seen, results, ahead) = rx
                .recv_timeout(Duration::from_secs(120))
                .unwrap_or_else(|e| panic!("{threads} threads: the driven loop hung ({e})"));
            assert_eq!(seen.len(), 4, "{threads} threads");
            assert!(
                seen.iter().all(|i| i.is_some()),
                "{threads} threads: {seen:?}"
            );
            for (k, (got, want)) in results.iter().enumerate() {
                assert_eq!(got, want, "{threads} threads, job {k}");
            }
            assert_eq!(ahead, 2, "{threads} threads");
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
        // The same error when the epochs were prepared ahead (no NaN here:
        // a hint holding a NaN never equals the job's epochs, and the job
        // prepares its own).
        let mut job = self::job(&[(11, -1.0), (14, 0.0)]);
        let serial = evaluate_batch(&job.experiment, &job.epochs, &job.genomes)
            .expect_err("invalid epochs")
            .to_string();
        assert!(serial.contains("epoch 11"), "{serial}");
        let mut before = self::job(&[]);
        job.experiment = before.experiment.clone();
        before.next_epochs = Some(job.epochs.clone());
        let mut pool = LocalPool::new(Some(2)).expect("pool");
        pool.evaluate(&before).expect("valid job");
        let got = pool.evaluate(&job).expect_err("invalid epochs");
        assert_eq!(got.to_string(), serial);
        assert_eq!(pool.jobs_prepared_ahead(), 1);
    }
}
