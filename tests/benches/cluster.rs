//! Throughput: evaluations per second in-process (LocalPool, 2 threads)
//! against two local workers of one thread each (Farm over loopback gRPC),
//! on the paper-sized ESN experiment (N = 100, T = 200, K = 16) with
//! generations of 20 genomes. Prints figures; asserts nothing.
//!
//! `cargo bench -p integration --bench cluster`

use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use common::{Experiment, ExperimentSpec};
use integration::{job, WorkerProc};
use master::eval::{EvalJob, Evaluator, Farm, FarmConfig, LocalPool};

fn run(ev: &mut dyn Evaluator, jobs: &[EvalJob]) -> f64 {
    // One warm-up generation (connections, experiment transfer, rates).
    ev.evaluate(&jobs[0]).expect("warm-up");
    let start = Instant::now();
    let mut n = 0usize;
    for j in &jobs[1..] {
        n += ev.evaluate(j).expect("evaluation").len();
    }
    n as f64 / start.elapsed().as_secs_f64()
}

fn main() {
    let generations: u64 = std::env::var("BENCH_GENERATIONS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(15);
    let exp =
        Arc::new(Experiment::new(ExperimentSpec::default(), 1).expect("the default experiment"));
    let jobs: Vec<EvalJob> = (0..=generations).map(|g| job(&exp, g, 20)).collect();

    let mut local = LocalPool::new(Some(2)).expect("local pool");
    let local_rate = run(&mut local, &jobs);

    let bin = Path::new(env!("CARGO_BIN_EXE_it-worker"));
    let a = WorkerProc::start(bin, &["--threads", "1"]);
    let b = WorkerProc::start(bin, &["--threads", "1"]);
    let mut farm = Farm::connect(FarmConfig {
        workers: vec![a.name(), b.name()],
        ..FarmConfig::default()
    })
    .expect("farm");
    let farm_rate = run(&mut farm, &jobs);

    println!("cluster bench: ESN N=100, T=200, K=16, 20 genomes/generation, {generations} generations, {} cores", std::thread::available_parallelism().map_or(1, |n| n.get()));
    println!("in-process (LocalPool, 2 threads): {local_rate:.1} evaluations/s");
    println!("two local workers (Farm, 1 thread each): {farm_rate:.1} evaluations/s");
    println!("farm / in-process: {:.1}%", 100.0 * farm_rate / local_rate);
    for s in farm.stats() {
        println!("  {s}");
    }
}
