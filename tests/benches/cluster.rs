//! Throughput: evaluations per second in-process (LocalPool, all cores)
//! against two local worker processes (Farm over loopback gRPC), on the
//! paper-sized ESN experiment (N = 100, T = 200; K = 16 epochs unless
//! `BENCH_EPOCHS`), measured in alternating rounds (in-process, farm,
//! in-process, ...) on the same jobs, so that the machine's other load
//! weighs on both alike. Beside wall-clock throughput it gives CPU seconds
//! per evaluation: of this process in the in-process rounds, and of this
//! process plus both workers in the farm rounds (the farm's overhead in CPU,
//! whatever the load). Prints figures and the load average; asserts nothing.
//!
//! `cargo bench -p integration --bench cluster`
//!
//! Knobs (environment): `BENCH_SECONDS` (per side, default 12),
//! `BENCH_GENOMES` (per job, default 200), `BENCH_EPOCHS` (default 16),
//! `BENCH_THREADS` (per worker; default: the worker's own default, all
//! cores), `BENCH_TARGET_MS`, `BENCH_MIN_MS`, `BENCH_IN_FLIGHT` (the farm's
//! batch sizing and requests in flight per worker).

use std::path::Path;
use std::sync::Arc;
use std::time::{Duration, Instant};

use common::{Experiment, ExperimentSpec};
use integration::{job, WorkerProc};
use master::eval::{EvalJob, Evaluator, Farm, FarmConfig, LocalPool};

fn env<T: std::str::FromStr>(name: &str) -> Option<T> {
    std::env::var(name).ok().and_then(|v| v.parse().ok())
}

/// utime + stime of a process, seconds (Linux `/proc/PID/stat`).
fn cpu_seconds(pid: &str) -> f64 {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
    // Fields after the parenthesised command name: utime is the 14th field.
    let after = stat.rsplit_once(')').map_or("", |(_, r)| r);
    let f: Vec<&str> = after.split_whitespace().collect();
    let ticks: f64 = f.get(11).and_then(|v| v.parse().ok()).unwrap_or(0.0)
        + f.get(12).and_then(|v| v.parse().ok()).unwrap_or(0.0);
    ticks / 100.0
}

fn load() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_else(|_| "?".into())
}

#[derive(Default)]
struct Side {
    evals: u64,
    wall: f64,
    cpu: f64,
}

fn round(ev: &mut dyn Evaluator, jobs: &[EvalJob], pids: &[String], side: &mut Side) {
    let cpu = |pids: &[String]| pids.iter().map(|p| cpu_seconds(p)).sum::<f64>();
    let (c0, t0) = (cpu(pids), Instant::now());
    for j in jobs {
        side.evals += ev.evaluate(j).expect("evaluation").len() as u64;
    }
    side.wall += t0.elapsed().as_secs_f64();
    side.cpu += cpu(pids) - c0;
}

fn main() {
    let seconds: f64 = env("BENCH_SECONDS").unwrap_or(12.0);
    let genomes: usize = env("BENCH_GENOMES").unwrap_or(200);
    let epochs: u32 = env("BENCH_EPOCHS").unwrap_or(16);
    let threads: Option<String> = std::env::var("BENCH_THREADS").ok();
    let mut spec = ExperimentSpec::default();
    spec.epoch.epochs = epochs;
    let exp = Arc::new(Experiment::new(spec, 1).expect("the default experiment"));

    let bin = Path::new(env!("CARGO_BIN_EXE_it-worker"));
    let args: Vec<&str> = match &threads {
        Some(t) => vec!["--threads", t.as_str()],
        None => vec![],
    };
    let a = WorkerProc::start(bin, &args);
    let b = WorkerProc::start(bin, &args);
    let mut config = FarmConfig {
        workers: vec![a.name(), b.name()],
        ..FarmConfig::default()
    };
    if let Some(ms) = env::<u64>("BENCH_TARGET_MS") {
        config.target_batch = Duration::from_millis(ms);
    }
    if let Some(ms) = env::<u64>("BENCH_MIN_MS") {
        config.min_batch = Duration::from_millis(ms);
    }
    if let Some(n) = env::<usize>("BENCH_IN_FLIGHT") {
        config.max_in_flight = n;
    }
    let mut farm = Farm::connect(config).expect("farm");
    let mut local = LocalPool::new(None).expect("local pool");

    // Warm-up: connections, experiment upload, measured rates.
    let warm: Vec<EvalJob> = (0..3).map(|g| job(&exp, g, genomes)).collect();
    for j in &warm {
        local.evaluate(j).expect("warm-up");
        farm.evaluate(j).expect("warm-up");
    }
    // Rounds of about a second: as many jobs as the in-process pool does
    // in one second, the same jobs on the farm.
    let t = Instant::now();
    local.evaluate(&job(&exp, 3, genomes)).expect("timing");
    let per_job = t.elapsed().as_secs_f64();
    let jobs_per_round = ((1.0 / per_job).round() as u64).max(1);
    let rounds = (seconds.round() as u64).max(2);

    let me = std::process::id().to_string();
    let all = [me.clone(), a.pid().to_string(), b.pid().to_string()];
    let (mut l, mut f) = (Side::default(), Side::default());
    let load_before = load();
    let mut g = 10u64;
    for r in 0..rounds {
        let jobs: Vec<EvalJob> = (g..g + jobs_per_round)
            .map(|g| job(&exp, g, genomes))
            .collect();
        g += jobs_per_round;
        // Alternate which side goes first.
        if r % 2 == 0 {
            round(&mut local, &jobs, std::slice::from_ref(&me), &mut l);
            round(&mut farm, &jobs, &all, &mut f);
        } else {
            round(&mut farm, &jobs, &all, &mut f);
            round(&mut local, &jobs, std::slice::from_ref(&me), &mut l);
        }
    }
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    println!(
        "cluster bench: ESN N=100, T=200, K={epochs}, {genomes} genomes/job, {rounds} rounds of {jobs_per_round} jobs per side, {cores} cores, worker threads {}",
        threads.as_deref().unwrap_or("default")
    );
    println!("load average before: {load_before}; after: {}", load());
    let (lr, fr) = (l.evals as f64 / l.wall, f.evals as f64 / f.wall);
    println!(
        "in-process (LocalPool, {} threads): {lr:.1} evaluations/s, {:.1} us CPU/evaluation",
        local.threads(),
        1e6 * l.cpu / l.evals as f64
    );
    println!(
        "two local workers (Farm): {fr:.1} evaluations/s, {:.1} us CPU/evaluation (master + workers)",
        1e6 * f.cpu / f.evals as f64
    );
    println!(
        "farm / in-process: {:.1}% of the throughput, {:.1}% of the CPU per evaluation",
        100.0 * fr / lr,
        100.0 * (f.cpu / f.evals as f64) / (l.cpu / l.evals as f64)
    );
    for s in farm.stats() {
        println!("  {s}");
    }
}
