//! The generation loop of one run: ask, draw the generation's epochs, farm
//! the evaluation, Vickrey, tell; monitor, log, checkpoint.
//!
//! A run is a pure function of its configuration, its index and the build:
//! every random stream comes from [`common::seeds`] with the run's seed, the
//! evaluator returns results in genome order, and a checkpoint holds the whole
//! state (optimiser, Vickrey, champion, the lengths of the CSV files), so a
//! run killed and resumed writes the same bytes as one left alone.
//!
//! Files of `DIR/<config>/run-<k>/`:
//! - `config.toml`: the resolved configuration, with the run's seed and the
//!   build fingerprint (comment lines);
//! - `generations.csv`: one row per generation (raw training fitness);
//! - `monitor.csv`: one row per monitoring test (SPEC §7);
//! - `champion.json`: the champion, its genome and its final test;
//! - `timing.csv`: wall-clock figures (the only file that differs between two
//!   runs of the same configuration);
//! - `checkpoint.json`: the state to resume from (atomic writes).

pub mod files;
pub mod optimizer;
pub mod stats;

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};

use common::epoch::EpochDesc;
use common::experiment::Experiment;
use common::Genome;

use crate::config::RunConfig;
use crate::eval::{EvalJob, Evaluator};
use crate::optim::vickrey::Vickrey;
use crate::optim::{Optimizer, Scored};
use files::{num, Csv, FileError};
use optimizer::RunOptimizer;
use stats::{quantile, TestStats};

/// Columns of `generations.csv`.
pub const GENERATIONS_HEADER: &[&str] = &[
    "generation",
    "evaluations",
    "best",
    "q1",
    "median",
    "q3",
    "worst",
    "threshold",
    "sigma_or_species",
];
/// Columns of `monitor.csv`.
pub const MONITOR_HEADER: &[&str] = &[
    "evaluations",
    "generation",
    "train_fitness",
    "test_fitness",
    "success",
    "stay",
    "direct",
    "time_mean",
    "time_sd",
];
/// Columns of `timing.csv`.
pub const TIMING_HEADER: &[&str] = &["generation", "evaluations", "seconds", "evals_per_second"];

/// Why a run failed.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error(transparent)]
    File(#[from] FileError),
    #[error("evaluation failed at generation {generation}: {source}")]
    Eval {
        generation: u64,
        #[source]
        source: crate::eval::EvalError,
    },
    #[error("the optimiser refused: {0}")]
    Optim(#[from] crate::optim::OptimError),
    #[error("cannot build the experiment: {0}")]
    Experiment(String),
    #[error("checkpoint {path}: {message}")]
    Checkpoint { path: PathBuf, message: String },
}

/// The run's champion: the monitored individual with the best test.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Champion {
    pub genome: Genome,
    pub evaluations: u64,
    pub generation: u64,
    pub train_fitness: f64,
    pub test: TestStats,
}

/// What `champion.json` holds: enough to replay the controller anywhere.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ChampionFile {
    pub config: String,
    pub run: u32,
    pub run_seed: u64,
    pub experiment: common::spec::ExperimentSpec,
    pub champion: Champion,
    pub final_test: TestStats,
}

/// The whole state of a run between generations.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Checkpoint {
    pub format: u32,
    pub optimizer: RunOptimizer,
    pub vickrey: Option<Vickrey>,
    pub generation: u64,
    pub evaluations: u64,
    pub next_monitor: u64,
    pub monitors: u64,
    pub latest_best: Option<(Genome, f64)>,
    pub last_monitored_at: Option<u64>,
    pub champion: Option<Champion>,
    pub generations_len: u64,
    pub monitor_len: u64,
    pub timing_len: u64,
    pub finished: bool,
}

const CHECKPOINT_FORMAT: u32 = 1;

/// Events for progress displays (the loop never prints).
pub trait Observer {
    /// A generation was told.
    fn generation(&mut self, _g: &GenerationEvent) {}
    /// A monitoring test finished.
    fn monitor(&mut self, _evaluations: u64, _test: &TestStats) {}
    /// The run finished (the champion's final test).
    fn finished(&mut self, _final_test: Option<&TestStats>) {}
}

/// An observer that ignores everything.
pub struct Silent;
impl Observer for Silent {}

/// One generation's figures, for progress displays.
#[derive(Debug, Clone)]
pub struct GenerationEvent {
    pub generation: u64,
    pub evaluations: u64,
    pub budget: u64,
    pub best: f64,
    pub evals_per_second: f64,
}

/// The seed of run `k` of a configuration with base seed `seed`.
pub fn run_seed(seed: u64, run_index: u32) -> u64 {
    common::seeds::derive(seed, "run", 0, u64::from(run_index))
}

/// A fingerprint of this build: package version and simulator revision.
pub fn build_fingerprint() -> String {
    format!("master-{}", env!("CARGO_PKG_VERSION"))
}

/// The folder of run `k`: `out/<config>/run-<k>`.
pub fn run_dir(out: &Path, cfg: &RunConfig, run_index: u32) -> PathBuf {
    out.join(&cfg.name).join(format!("run-{run_index}"))
}

/// Run (or resume, if `dir` holds a checkpoint) run `run_index` of `cfg`.
/// Returns the champion file, also written to `dir/champion.json`.
pub fn run_one(
    cfg: &RunConfig,
    run_index: u32,
    dir: &Path,
    evaluator: &mut dyn Evaluator,
    observer: &mut dyn Observer,
) -> Result<ChampionFile, RunError> {
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| FileError { path, source }
    };
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    let seed = run_seed(cfg.run.seed, run_index);
    let spec = cfg.experiment.clone();
    let experiment = Arc::new(
        Experiment::new(spec.clone(), seed).map_err(|e| RunError::Experiment(e.to_string()))?,
    );
    let ckpt_path = dir.join("checkpoint.json");
    let resumed: Option<Checkpoint> = if ckpt_path.exists() {
        let text = std::fs::read(&ckpt_path).map_err(io(&ckpt_path))?;
        let c: Checkpoint = serde_json::from_slice(&text).map_err(|e| RunError::Checkpoint {
            path: ckpt_path.clone(),
            message: e.to_string(),
        })?;
        if c.format != CHECKPOINT_FORMAT {
            return Err(RunError::Checkpoint {
                path: ckpt_path.clone(),
                message: format!(
                    "format {} but this build reads {CHECKPOINT_FORMAT}",
                    c.format
                ),
            });
        }
        Some(c)
    } else {
        None
    };

    let resolved = resolved_config(cfg, run_index, seed)?;
    if resumed.is_none() {
        files::write_atomic(&dir.join("config.toml"), resolved.as_bytes())?;
    }
    let mut gens = Csv::open(
        &dir.join("generations.csv"),
        GENERATIONS_HEADER,
        resumed.as_ref().map(|c| c.generations_len),
    )?;
    let mut mons = Csv::open(
        &dir.join("monitor.csv"),
        MONITOR_HEADER,
        resumed.as_ref().map(|c| c.monitor_len),
    )?;
    let mut timing = Csv::open(
        &dir.join("timing.csv"),
        TIMING_HEADER,
        resumed.as_ref().map(|c| c.timing_len),
    )?;

    let mut st = match resumed {
        Some(c) => c,
        None => Checkpoint {
            format: CHECKPOINT_FORMAT,
            optimizer: RunOptimizer::new(cfg, seed)?,
            vickrey: spec
                .fitness
                .vickrey
                .then(|| Vickrey::new(common::seeds::derive(seed, "vickrey", 0, 0))),
            generation: 0,
            evaluations: 0,
            next_monitor: cfg.run.monitor_every,
            monitors: 0,
            latest_best: None,
            last_monitored_at: None,
            champion: None,
            generations_len: 0,
            monitor_len: 0,
            timing_len: 0,
            finished: false,
        },
    };

    let k = spec.epoch.epochs as usize;
    let budget = cfg.run.budget;
    // Checkpoints at monitoring points at least this far apart (the first
    // one of this process at the first monitoring point).
    let checkpoint_floor = cfg.run.checkpoint_interval();
    let mut last_checkpoint: Option<Instant> = None;
    while !st.finished && st.evaluations < budget && st.optimizer.stop().is_none() {
        let started = Instant::now();
        let candidates = st.optimizer.ask()?;
        let epochs: Arc<[EpochDesc]> =
            common::epoch::epochs(&spec, seed, "train", st.generation, k).into();
        // The next generation's epochs, for workers to prepare while the
        // optimiser runs (none when this generation spends the budget).
        let next_epochs = (st.evaluations + (candidates.len() as u64) < budget)
            .then(|| common::epoch::epochs(&spec, seed, "train", st.generation + 1, k).into());
        let job = EvalJob {
            experiment: experiment.clone(),
            epochs,
            genomes: candidates.iter().map(|c| c.genome.clone()).collect(),
            generation: st.generation,
            next_epochs,
        };
        let results = evaluator.evaluate(&job).map_err(|source| RunError::Eval {
            generation: st.generation,
            source,
        })?;
        let raw: Vec<f64> = results.iter().map(|r| r.fitness).collect();
        let threshold = st.vickrey.as_ref().and_then(|v| v.threshold());
        let pairs: Vec<_> = candidates
            .iter()
            .map(|c| c.id)
            .zip(raw.iter().copied())
            .collect();
        let scored: Vec<Scored> = match st.vickrey.as_mut() {
            Some(v) => v.transform(&pairs)?,
            None => crate::optim::vickrey::positional(&pairs)?,
        };
        st.optimizer.tell(&scored)?;
        st.generation += 1;
        st.evaluations += candidates.len() as u64;

        // The latest generation's best by raw fitness (first on ties).
        let mut best_i = 0;
        for (i, &f) in raw.iter().enumerate() {
            if f < raw[best_i] {
                best_i = i;
            }
        }
        st.latest_best = Some((candidates[best_i].genome.clone(), raw[best_i]));
        let mut sorted = raw.clone();
        sorted.sort_by(f64::total_cmp);
        gens.row(&[
            st.generation.to_string(),
            st.evaluations.to_string(),
            num(sorted[0]),
            num(quantile(&sorted, 0.25)),
            num(quantile(&sorted, 0.5)),
            num(quantile(&sorted, 0.75)),
            num(sorted[sorted.len() - 1]),
            threshold.map(num).unwrap_or_default(),
            num(st.optimizer.spread()),
        ])?;

        let done = st.evaluations >= budget || st.optimizer.stop().is_some();
        let monitored = st.evaluations >= st.next_monitor || done;
        if monitored {
            while st.next_monitor <= st.evaluations {
                st.next_monitor += cfg.run.monitor_every;
            }
            let test = monitor(&mut st, &experiment, &spec, seed, cfg, evaluator, &mut mons)?;
            observer.monitor(st.evaluations, &test);
        }
        let secs = started.elapsed().as_secs_f64();
        let eps = candidates.len() as f64 / secs.max(1e-9);
        timing.row(&[
            st.generation.to_string(),
            st.evaluations.to_string(),
            format!("{secs:.6}"),
            format!("{eps:.1}"),
        ])?;
        observer.generation(&GenerationEvent {
            generation: st.generation,
            evaluations: st.evaluations,
            budget,
            best: raw[best_i],
            evals_per_second: eps,
        });
        let since = last_checkpoint.map(|t| t.elapsed());
        let due = checkpoint_due(
            cfg.run.checkpoint_every,
            st.generation,
            monitored,
            since,
            checkpoint_floor,
        );
        if due || done {
            save_checkpoint(&mut st, &ckpt_path, &mut gens, &mut mons, &mut timing)?;
            last_checkpoint = Some(Instant::now());
        }
    }

    // Final test of the champion, from its own stream.
    let champion_file = match &st.champion {
        Some(ch) => {
            let epochs: Arc<[EpochDesc]> =
                common::epoch::epochs(&spec, seed, "final", 0, cfg.run.final_test_epochs as usize)
                    .into();
            let final_test = test_genome(evaluator, &experiment, epochs, &ch.genome, u64::MAX)?;
            ChampionFile {
                config: cfg.name.clone(),
                run: run_index,
                run_seed: seed,
                experiment: spec.clone(),
                champion: ch.clone(),
                final_test,
            }
        }
        None => {
            return Err(RunError::Experiment(
                "the run ended before any generation was evaluated".into(),
            ))
        }
    };
    let json = serde_json::to_vec_pretty(&champion_file).map_err(|e| RunError::Checkpoint {
        path: dir.join("champion.json"),
        message: e.to_string(),
    })?;
    files::write_atomic(&dir.join("champion.json"), &json)?;
    st.finished = true;
    save_checkpoint(&mut st, &ckpt_path, &mut gens, &mut mons, &mut timing)?;
    observer.finished(Some(&champion_file.final_test));
    Ok(champion_file)
}

/// Whether generation `generation` writes a checkpoint (besides the run's
/// last one, always written): every `every` generations if set, else at a
/// monitoring point once `floor` has passed `since` the last checkpoint
/// (`None`: none yet in this process).
fn checkpoint_due(
    every: Option<u64>,
    generation: u64,
    monitored: bool,
    since: Option<Duration>,
    floor: Duration,
) -> bool {
    match every {
        Some(every) => generation.is_multiple_of(every),
        None => monitored && since.is_none_or(|t| t >= floor),
    }
}

fn save_checkpoint(
    st: &mut Checkpoint,
    path: &Path,
    gens: &mut Csv,
    mons: &mut Csv,
    timing: &mut Csv,
) -> Result<(), RunError> {
    gens.sync()?;
    mons.sync()?;
    timing.sync()?;
    st.generations_len = gens.bytes_written();
    st.monitor_len = mons.bytes_written();
    st.timing_len = timing.bytes_written();
    let json = serde_json::to_vec(st).map_err(|e| RunError::Checkpoint {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    files::write_atomic(path, &json)?;
    Ok(())
}

/// Test the latest generation's best on fresh epochs; update the champion.
fn monitor(
    st: &mut Checkpoint,
    experiment: &Arc<Experiment>,
    spec: &common::spec::ExperimentSpec,
    seed: u64,
    cfg: &RunConfig,
    evaluator: &mut dyn Evaluator,
    mons: &mut Csv,
) -> Result<TestStats, RunError> {
    let (genome, train) = st.latest_best.clone().expect("a generation was told");
    let epochs: Arc<[EpochDesc]> = common::epoch::epochs(
        spec,
        seed,
        "test",
        st.monitors,
        cfg.run.test_epochs as usize,
    )
    .into();
    let test = test_genome(evaluator, experiment, epochs, &genome, st.generation)?;
    st.monitors += 1;
    st.last_monitored_at = Some(st.evaluations);
    mons.row(&[
        st.evaluations.to_string(),
        st.generation.to_string(),
        num(train),
        num(test.fitness),
        num(test.success),
        num(test.stay),
        num(test.direct),
        num(test.time_mean),
        num(test.time_sd),
    ])?;
    let better = st
        .champion
        .as_ref()
        .is_none_or(|c| test.better_than(&c.test));
    if better {
        st.champion = Some(Champion {
            genome,
            evaluations: st.evaluations,
            generation: st.generation,
            train_fitness: train,
            test: test.clone(),
        });
    }
    Ok(test)
}

fn test_genome(
    evaluator: &mut dyn Evaluator,
    experiment: &Arc<Experiment>,
    epochs: Arc<[EpochDesc]>,
    genome: &Genome,
    generation: u64,
) -> Result<TestStats, RunError> {
    let job = EvalJob {
        experiment: experiment.clone(),
        epochs,
        genomes: vec![genome.clone()],
        generation,
        next_epochs: None,
    };
    let mut r = evaluator
        .evaluate(&job)
        .map_err(|source| RunError::Eval { generation, source })?;
    let r = r.remove(0);
    Ok(TestStats::from_outcomes(&r.outcomes, r.fitness))
}

/// The configuration as run: TOML with the run's index, seed and build.
fn resolved_config(cfg: &RunConfig, run_index: u32, seed: u64) -> Result<String, RunError> {
    let body = toml::to_string(cfg).map_err(|e| RunError::Experiment(e.to_string()))?;
    Ok(format!(
        "# resolved configuration of run {run_index}\n# run_seed = {seed}\n# build = {}\n{body}",
        build_fingerprint()
    ))
}

#[cfg(test)]
mod tests {
    use super::checkpoint_due;
    use std::time::Duration;

    #[test]
    fn checkpoints_follow_every_or_else_monitoring_points_a_floor_apart() {
        let s = Duration::from_secs;
        // `every` set: that many generations, monitoring or not.
        assert!(checkpoint_due(Some(5), 10, false, Some(s(0)), s(10)));
        assert!(!checkpoint_due(Some(5), 11, true, None, s(10)));
        // Unset: only at monitoring points...
        assert!(!checkpoint_due(None, 7, false, None, s(10)));
        // ... the first one of the process at once ...
        assert!(checkpoint_due(None, 7, true, None, s(10)));
        // ... the next ones once the floor has passed.
        assert!(!checkpoint_due(None, 8, true, Some(s(9)), s(10)));
        assert!(checkpoint_due(None, 8, true, Some(s(10)), s(10)));
        // A floor of 0: every monitoring point.
        assert!(checkpoint_due(
            None,
            9,
            true,
            Some(Duration::ZERO),
            Duration::ZERO
        ));
    }
}
