//! The `master` command line: arguments are parsed (clap), then resolved into
//! run configurations and an evaluator; `anyhow` only at this top.

use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::{bail, Context, Result};
use clap::{Args, Parser, Subcommand};
use serde::{Deserialize, Serialize};

use crate::config::{RunConfig, DEFAULT_PRESET, PRESETS, TABLE1};
use crate::eval::{Evaluator, WorkerStats};
use crate::progress::Progress;
use crate::run;

const EXAMPLES: &str = "\
Examples:
  master run                                  # ESN + F_i + Vickrey, one run, in-process
  master run --preset neat-fi --budget 20000  # another preset, a smaller budget
  master run --config my.toml --runs 11 --out results
  master run --workers node1:50051,node2:50051 --token-file token
  master table1 --runs 11 --budget 200000     # the paper's Table I, then the report
  master resume results                        # continue an interrupted run or table1
  master report results                        # tables, tests and figures from the result files
  master compare results-a results-b           # pairwise tests across result folders
  master replay results/esn-fi-vickrey/run-0/champion.json --mazes 4 --out replay.png
  master presets                               # the presets, one line each
  master presets esn-fd > my.toml              # a preset with every field, to edit";

/// Memory-enhanced evolutionary robotics on the stochastic Tolman maze:
/// evolve ESN, NEAT or MLP controllers, in-process or over a cluster.
#[derive(Debug, Parser)]
#[command(name = "master", version, after_help = EXAMPLES)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Run one configuration (a preset or a file) R times.
    #[command(after_help = EXAMPLES)]
    Run(RunArgs),
    /// Run the paper's five Table I configurations, then write the report.
    Table1(Table1Args),
    /// Regenerate tables, tests and figures from the result files in DIR.
    ///
    /// Table I (table1.md, .csv), figure 6, each configuration's
    /// trajectories and, with two or more configurations, their pairwise
    /// tests (comparisons.md, .csv: Mann-Whitney U, Vargha-Delaney A12,
    /// Holm's adjustment).
    Report {
        /// The folder given to `--out`.
        dir: PathBuf,
    },
    /// Test the configurations of one or more result folders against each
    /// other.
    ///
    /// For every pair of configurations found in the folders (each given to
    /// `--out` of a `run` or `table1`): Mann-Whitney U, Vargha-Delaney A12
    /// and Holm's adjustment on success, stay, direct and time to target,
    /// as `report` writes them to comparisons.md. Printed as Markdown;
    /// with --out also written as comparisons.md and comparisons.csv.
    #[command(after_help = "Example:\n  master compare results-esn results-mlp --out compared")]
    Compare {
        /// Result folders; their configurations' names must differ.
        #[arg(required = true)]
        dirs: Vec<PathBuf>,
        /// Also write comparisons.md and comparisons.csv into this folder.
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Continue an interrupted `run` or `table1` from its checkpoints.
    Resume {
        /// The folder given to `--out`.
        dir: PathBuf,
        #[command(flatten)]
        cluster: ClusterArgs,
    },
    /// Draw a saved controller's trajectories in fresh mazes.
    Replay {
        /// A `champion.json` from a run folder.
        champion: PathBuf,
        /// How many stochastic mazes.
        #[arg(long, default_value_t = 3)]
        mazes: u32,
        /// Use the fixed maze (east end closed) instead.
        #[arg(long)]
        fixed: bool,
        /// Seed of the replay mazes.
        #[arg(long, default_value_t = 7)]
        seed: u64,
        /// Also test the controller on this many further fresh mazes (of the
        /// same kind) and print its success, stay and direct rates and time
        /// to target.
        #[arg(long, default_value_t = 0)]
        test: u32,
        /// The picture to write (PNG; an .svg name writes SVG).
        #[arg(long)]
        out: PathBuf,
    },
    /// List the presets; with a NAME, print that preset with every field
    /// filled in (a template for `run --config`).
    Presets {
        /// A preset to print in full, defaults included.
        name: Option<String>,
    },
    /// Measure ns per robot-step, optimiser overheads and (with --workers)
    /// the farm's throughput against in-process.
    Bench(crate::bench::BenchArgs),
}

/// Where evaluations run: in-process (default) or on workers.
#[derive(Debug, Clone, Args, Serialize, Deserialize, Default)]
pub struct ClusterArgs {
    /// Workers as host:port, comma separated; a name that resolves to several
    /// addresses counts as several workers. None: evaluate in-process.
    #[arg(long, value_delimiter = ',')]
    pub workers: Vec<String>,
    /// Give up when no worker has served for this long (seconds).
    #[arg(long, default_value_t = 60)]
    pub worker_wait: u64,
    /// Re-resolve the worker names this often (seconds): addresses that
    /// appear join as new workers, those that vanish leave.
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u64).range(1..))]
    #[serde(default)]
    pub resolve_every: u64,
    /// A file holding the shared worker token.
    #[arg(long)]
    pub token_file: Option<PathBuf>,
    /// CA certificate to verify workers' TLS certificates (enables TLS).
    #[arg(long)]
    pub tls_ca: Option<PathBuf>,
    /// Client certificate for mutual TLS.
    #[arg(long, requires = "tls_key")]
    pub tls_cert: Option<PathBuf>,
    /// Client key for mutual TLS.
    #[arg(long, requires = "tls_cert")]
    pub tls_key: Option<PathBuf>,
    /// Threads of the in-process pool (default: all cores). With several
    /// runs to do, in-process runs go side by side, one thread each (runs
    /// are independent, so the numbers are the same either way).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Runs that go side by side when there are several to do (runs are
    /// independent, so the numbers are the same either way). Default:
    /// in-process, one per thread; with --workers, one per worker address
    /// the names resolve to at the start (at most 16), each run with its
    /// own connections to every worker, so that one run's generation
    /// barrier does not idle the cluster.
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..))]
    #[serde(default)]
    pub runs_at_once: Option<u32>,
}

#[derive(Debug, Args)]
pub struct RunArgs {
    /// A preset name (see `master presets`); default esn-fi-vickrey.
    #[arg(long, conflicts_with = "config")]
    pub preset: Option<String>,
    /// An experiment file (TOML; a preset file is a template).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Independent runs (overrides the file's run.runs).
    #[arg(long)]
    pub runs: Option<u32>,
    /// Base seed (overrides run.seed).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Evaluations per run (overrides run.budget).
    #[arg(long)]
    pub budget: Option<u64>,
    /// Results folder.
    #[arg(long, default_value = "results")]
    pub out: PathBuf,
    #[command(flatten)]
    pub cluster: ClusterArgs,
}

#[derive(Debug, Args)]
pub struct Table1Args {
    /// Runs per configuration (the paper: 11).
    #[arg(long, default_value_t = 11)]
    pub runs: u32,
    /// Evaluations per run (the paper: 200,000).
    #[arg(long, default_value_t = 200_000)]
    pub budget: u64,
    /// Base seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Results folder.
    #[arg(long, default_value = "results")]
    pub out: PathBuf,
    #[command(flatten)]
    pub cluster: ClusterArgs,
}

/// What `DIR/session.json` records, so that `resume` and `report` know what
/// was asked.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Session {
    pub command: String,
    pub configs: Vec<RunConfig>,
}

/// Entry point of the `master` binary.
pub fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    crate::progress::init_tracing();
    match dispatch(cli) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", error_text(&e));
            std::process::ExitCode::from(1)
        }
    }
}

/// `e` and its causes, outermost first, joined by `": "` (anyhow's `{:#}`),
/// except that a cause whose text its parent's message already ends with is
/// not repeated: several of our errors both show their source in their own
/// message and return it from `source()`, and `{:#}` printed each such
/// message twice ("... no worker name resolved (x): no worker ... (x)").
pub fn error_text(e: &anyhow::Error) -> String {
    let mut out = String::new();
    let mut parent = String::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if !out.is_empty() && parent.ends_with(&text) {
            parent = text;
            continue;
        }
        if !out.is_empty() {
            out.push_str(": ");
        }
        out.push_str(&text);
        parent = text;
    }
    out
}

fn dispatch(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Bench(args) => crate::bench::run(&args),
        Command::Presets { name: None } => {
            for (name, _) in PRESETS {
                let cfg = RunConfig::preset(name)?;
                println!("{name:<20} {}", cfg.description);
            }
            Ok(())
        }
        Command::Presets { name: Some(name) } => {
            print!("{}", RunConfig::preset(&name)?.template()?);
            Ok(())
        }
        Command::Run(args) => {
            let mut cfg = match (&args.preset, &args.config) {
                (_, Some(path)) => RunConfig::from_file(path)?,
                (Some(name), None) => RunConfig::preset(name)?,
                (None, None) => RunConfig::preset(DEFAULT_PRESET)?,
            };
            if let Some(r) = args.runs {
                cfg.run.runs = r;
            }
            if let Some(s) = args.seed {
                cfg.run.seed = s;
            }
            if let Some(b) = args.budget {
                cfg.run.budget = b;
            }
            cfg.validate("the command line")?;
            let session = Session {
                command: "run".into(),
                configs: vec![cfg],
            };
            start_session(&args.out, &session)?;
            execute(&args.out, &session, &args.cluster)
        }
        Command::Table1(args) => {
            let mut configs = Vec::new();
            for name in TABLE1 {
                let mut cfg = RunConfig::preset(name)?;
                cfg.run.runs = args.runs;
                cfg.run.budget = args.budget;
                cfg.run.seed = args.seed;
                cfg.validate("the command line")?;
                configs.push(cfg);
            }
            let session = Session {
                command: "table1".into(),
                configs,
            };
            start_session(&args.out, &session)?;
            execute(&args.out, &session, &args.cluster)
        }
        Command::Resume { dir, cluster } => {
            let path = dir.join("session.json");
            let text = std::fs::read(&path).with_context(|| {
                format!(
                    "cannot read {}: is {} a folder given to `master run --out`?",
                    path.display(),
                    dir.display()
                )
            })?;
            let session: Session = serde_json::from_slice(&text)
                .with_context(|| format!("{} is not a session file", path.display()))?;
            execute(&dir, &session, &cluster)
        }
        Command::Report { dir } => {
            let written = crate::report::write_report(&dir)?;
            for p in written {
                println!("wrote {}", p.display());
            }
            Ok(())
        }
        Command::Compare { dirs, out } => {
            let rows = crate::report::compare_dirs(&dirs)?;
            print!("{}", crate::compare::comparisons_markdown(&rows));
            if let Some(out) = out {
                std::fs::create_dir_all(&out)
                    .with_context(|| format!("cannot create {}", out.display()))?;
                println!();
                for p in crate::report::write_comparisons(&out, &rows)? {
                    println!("wrote {}", p.display());
                }
            }
            Ok(())
        }
        Command::Replay {
            champion,
            mazes,
            fixed,
            seed,
            test,
            out,
        } => {
            if let Some(line) = crate::report::replay(&champion, mazes, fixed, seed, test, &out)? {
                println!("{line}");
            }
            println!("wrote {}", out.display());
            Ok(())
        }
    }
}

fn start_session(out: &Path, session: &Session) -> Result<()> {
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let path = out.join("session.json");
    if path.exists() {
        let text = std::fs::read(&path)?;
        if let Ok(old) = serde_json::from_slice::<Session>(&text) {
            let same = old.command == session.command && old.configs == session.configs;
            if !same {
                bail!(
                    "{} already holds results of another experiment; use `master resume {}` to continue it, or a new --out",
                    out.display(),
                    out.display()
                );
            }
        }
    }
    run::files::write_atomic(&path, &serde_json::to_vec_pretty(session)?)?;
    Ok(())
}

/// Build the evaluator the arguments ask for.
pub fn evaluator(cluster: &ClusterArgs) -> Result<Box<dyn Evaluator>> {
    if cluster.workers.is_empty() {
        return Ok(Box::new(crate::eval::LocalPool::new(cluster.threads)?));
    }
    let token = match &cluster.token_file {
        Some(p) => Some(
            std::fs::read_to_string(p)
                .with_context(|| format!("cannot read token file {}", p.display()))?
                .trim()
                .to_string(),
        ),
        None => None,
    };
    let config = crate::eval::FarmConfig {
        workers: cluster.workers.clone(),
        worker_wait: Duration::from_secs(cluster.worker_wait),
        resolve_every: Duration::from_secs(cluster.resolve_every.max(1)),
        token,
        tls_ca: cluster.tls_ca.clone(),
        tls_cert: cluster.tls_cert.clone(),
        tls_key: cluster.tls_key.clone(),
        ..Default::default()
    };
    Ok(Box::new(crate::eval::Farm::connect(config)?))
}

/// A run still to do: its configuration, index, place in the session
/// (1-based) and folder.
struct PendingRun<'a> {
    cfg: &'a RunConfig,
    index: u32,
    place: u64,
    dir: PathBuf,
}

fn execute(out: &Path, session: &Session, cluster: &ClusterArgs) -> Result<()> {
    let total: u64 = session.configs.iter().map(|c| u64::from(c.run.runs)).sum();
    let mut pending = Vec::new();
    let mut place = 0u64;
    for cfg in &session.configs {
        for k in 0..cfg.run.runs {
            place += 1;
            let dir = run::run_dir(out, cfg, k);
            if dir.join("champion.json").exists() && is_finished(&dir) {
                tracing::info!(config = %cfg.name, run = k, "already finished, skipped");
                continue;
            }
            pending.push(PendingRun {
                cfg,
                index: k,
                place,
                dir,
            });
        }
    }
    let local = cluster.workers.is_empty();
    let threads = if local {
        crate::eval::LocalPool::resolve_threads(cluster.threads)?
    } else {
        1 // the farm's workers parallelise
    };
    let wanted = match cluster.runs_at_once {
        Some(n) => n as usize,
        None if local => threads,
        None if pending.len() < 2 => 1,
        None => worker_addresses(&cluster.workers).min(MAX_DEFAULT_FARM_RUNS),
    };
    let slots = wanted.min(pending.len()).max(1);
    if slots > 1 {
        let per_slot = (threads / slots).max(1);
        let make = || -> Result<Box<dyn Evaluator>> {
            if local {
                Ok(Box::new(crate::eval::LocalPool::new(Some(per_slot))?))
            } else {
                evaluator(cluster)
            }
        };
        let described = run_side_by_side(&pending, total, slots, &make)?;
        if !local {
            for (i, (describe, stats)) in described.iter().enumerate() {
                println!("workers, runs' slot {} of {slots} ({describe}):", i + 1);
                for w in stats {
                    println!("  {w}");
                }
            }
        }
    } else {
        let mut evaluator = evaluator(cluster)?;
        for p in &pending {
            let mut progress = Progress::new(&run_label(p, total), p.cfg.run.budget, None);
            let champion = run_pending(p, evaluator.as_mut(), &mut progress)?;
            progress.finish(&champion.final_test);
        }
        if !local {
            println!("workers ({}):", evaluator.describe());
            for w in &evaluator.stats() {
                println!("  {w}");
            }
        }
    }
    let written = crate::report::write_report(out)?;
    println!("results in {}", out.display());
    for p in written {
        println!("  {}", p.display());
    }
    Ok(())
}

fn run_label(p: &PendingRun, total: u64) -> String {
    format!("{} run {} ({}/{total})", p.cfg.name, p.index, p.place)
}

/// One pending run, its generation loop driven by the evaluator (on one of
/// an in-process pool's threads: see [`Evaluator::drive`]).
fn run_pending(
    p: &PendingRun,
    evaluator: &mut dyn Evaluator,
    progress: &mut Progress,
) -> Result<run::ChampionFile> {
    let mut outcome = None;
    evaluator.drive(&mut |ev| {
        outcome = Some(run::run_one(p.cfg, p.index, &p.dir, ev, progress));
    });
    let outcome = outcome.expect("drive runs its body");
    outcome.with_context(|| {
        format!(
            "{} run {} (its checkpoint is in {})",
            p.cfg.name,
            p.index,
            p.dir.display()
        )
    })
}

/// The most runs that go through the farm at once unless `--runs-at-once`
/// asks for more (each holds an experiment and two sets of epochs in every
/// worker's cache, which keeps 32 experiments by default).
const MAX_DEFAULT_FARM_RUNS: usize = 16;

/// How many addresses the worker names resolve to now (a name that does
/// not resolve yet counts once): the default number of runs at once on a
/// farm, so that a compose or Kubernetes service name counts its replicas.
fn worker_addresses(names: &[String]) -> usize {
    use std::net::ToSocketAddrs;
    names
        .iter()
        .map(|n| n.to_socket_addrs().map_or(1, |a| a.count().max(1)))
        .sum()
}

/// Runs side by side: `slots` threads, each with its own evaluator from
/// `make` (an in-process pool of its share of the threads, or a farm with
/// its own connections to every worker), take the pending runs in order. A
/// run's numbers do not depend on its evaluator, so this changes only the
/// wall time: one run's generation barrier (CMA-ES waits for its slowest
/// genome) no longer idles the other cores. After a failure no new run
/// starts; the others finish and the first error is returned. Returns each
/// slot's evaluator described, with its workers' statistics.
fn run_side_by_side(
    pending: &[PendingRun],
    total: u64,
    slots: usize,
    make: &(dyn Fn() -> Result<Box<dyn Evaluator>> + Sync),
) -> Result<Vec<(String, Vec<WorkerStats>)>> {
    use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
    let next = AtomicUsize::new(0);
    let failed = AtomicBool::new(false);
    let bars = indicatif::MultiProgress::new();
    let slot = || -> Result<(String, Vec<WorkerStats>)> {
        let mut evaluator = make()?;
        while !failed.load(Ordering::SeqCst) {
            let Some(p) = pending.get(next.fetch_add(1, Ordering::SeqCst)) else {
                break;
            };
            let mut progress = Progress::new(&run_label(p, total), p.cfg.run.budget, Some(&bars));
            match run_pending(p, evaluator.as_mut(), &mut progress) {
                Ok(champion) => progress.finish(&champion.final_test),
                Err(e) => {
                    failed.store(true, Ordering::SeqCst);
                    return Err(e);
                }
            }
        }
        Ok((evaluator.describe(), evaluator.stats()))
    };
    let outcomes: Vec<Result<(String, Vec<WorkerStats>)>> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..slots).map(|_| s.spawn(slot)).collect();
        handles
            .into_iter()
            .map(|h| {
                h.join()
                    .unwrap_or_else(|_| Err(anyhow::anyhow!("a run's thread panicked")))
            })
            .collect()
    });
    outcomes.into_iter().collect()
}

fn is_finished(dir: &Path) -> bool {
    std::fs::read(dir.join("checkpoint.json"))
        .ok()
        .and_then(|b| serde_json::from_slice::<serde_json::Value>(&b).ok())
        .and_then(|v| v.get("finished").and_then(|f| f.as_bool()))
        .unwrap_or(false)
}

#[cfg(test)]
mod tests {
    use super::error_text;
    use anyhow::Context;
    use std::time::Duration;

    #[test]
    fn an_error_whose_message_holds_its_source_names_the_source_once() {
        let eval = crate::eval::EvalError::NoWorkers {
            waited: Duration::from_secs(60),
            detail: "no worker name resolved (nohost:1)".into(),
        };
        let run: Result<(), _> = Err(crate::run::RunError::Eval {
            generation: 0,
            source: eval,
        });
        let e = run.context("esn-fi-vickrey run 0").unwrap_err();
        let text = error_text(&e);
        assert_eq!(
            text,
            "esn-fi-vickrey run 0: evaluation failed at generation 0: no worker could serve \
             for 60s (--worker-wait): no worker name resolved (nohost:1)"
        );
        // What `{:#}` printed before: the whole cause twice.
        assert_eq!(format!("{e:#}").matches("no worker could serve").count(), 2);
    }

    #[test]
    fn a_source_missing_from_its_parents_message_is_still_shown() {
        let io = std::io::Error::new(std::io::ErrorKind::NotFound, "no such file");
        let r: Result<(), _> = Err(io);
        let e = r
            .context("cannot read a.toml")
            .context("run 0")
            .unwrap_err();
        assert_eq!(error_text(&e), "run 0: cannot read a.toml: no such file");
    }
}
