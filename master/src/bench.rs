//! `master bench`: the figures a user needs to size a cluster.
//!
//! - `ns_per_step`: CPU time of this thread per robot-step, for ESN-100,
//!   the MLP and NEAT networks of 50 hidden nodes, through the production
//!   path ([`common::eval::evaluate_prepared`], the lockstep lanes), single
//!   thread, on genomes whose robots stay still (so that every one of the
//!   `K x T` steps is simulated, controller and sensors doing all their
//!   work: the worst case per evaluation); beside it `us_per_eval` (one
//!   evaluation = `K` epochs) and `evals_per_s_per_core`; and
//!   `us_per_eval_sigma0`, on genomes drawn as CMA-ES's first generation
//!   (`σ0` of SPEC §9; most robots freeze early, so evaluations are
//!   cheaper).
//! - `cma_overhead_us_per_eval`: CMA-ES ask + tell CPU time per evaluation
//!   on the ESN-100 readout (n = 200, default λ), the fitness being a cheap
//!   quadratic.
//! - `neat_ms_per_generation`: NEAT (`tolman` preset, population 500) ask +
//!   tell CPU time per generation, with random fitness.
//! - `us_prepare_epochs`: CPU time to prepare the K = 16 epochs of a job
//!   (each worker does it once per batch, the in-process pool once per job).
//! - with `--workers`: evaluations/s of the in-process pool
//!   (`local_evals_per_s`, all local cores) and of the farm on the given
//!   workers (`cluster_evals_per_s`) on the same ESN-100 jobs (200 genomes
//!   drawn as at `σ0`), and `cluster_efficiency = cluster / local`; on
//!   workers running on this machine it is the fraction of in-process
//!   throughput the farm keeps (1 = no overhead). The two are measured in
//!   alternating rounds (in-process, farm, in-process, ...) so that the
//!   machine's other load weighs on both alike. `cluster_workloads` gives
//!   the same for smaller and cheaper jobs: a CMA-ES generation of ESN-100
//!   (λ = 19 genomes), and 200 genomes on K = 4 epochs (a quarter of the
//!   compute per evaluation, as a faster simulator would give). Beside
//!   each, `master_cpu_us_per_eval`: the CPU time of this whole process
//!   (every thread: the farm's, its runtime's) per evaluation while the
//!   farm runs, what the master spends on the network, encoding and
//!   bookkeeping of each evaluation it farms out; add
//!   `cma_overhead_us_per_eval` for what one CMA-ES run's master costs per
//!   evaluation (the headline `cluster_master_cpu_us_per_eval` is the
//!   first workload's, `null` where the process's CPU time cannot be read).
//!
//! With `--rounds N` the single-thread figures above are measured `N`
//! times, each round all of them in turn, and each figure reported is its
//! lowest over the rounds (on a shared machine, the round least disturbed
//! by other load; `evals_per_s_per_core` follows the lowest `us_per_eval`);
//! the JSON's `range` gives `[lowest, median, highest]` of each (the three
//! are equal with one round), and `rounds` the count. The farm figures are
//! measured once, after the rounds.
//!
//! Times are CPU time of the measuring thread (`/proc/thread-self/schedstat`
//! on Linux, wall time elsewhere) so that a loaded machine inflates them
//! less; the pool and the farm are measured in wall time (they use several
//! threads and processes). `--json` prints one JSON object as the last line.

use std::sync::Arc;
use std::time::Instant;

use anyhow::{Context, Result};
use common::controller::{esn::EsnSpec, mlp::MlpSpec, neat, ControllerSpec};
use common::epoch::{epochs, EpochDesc, PreparedEpoch};
use common::eval::evaluate_prepared;
use common::seeds::{rng, uniform};
use common::{Experiment, ExperimentSpec, Genome};
use serde_json::json;

use crate::cli::ClusterArgs;
use crate::eval::{EvalJob, Evaluator};
use crate::optim::cma::CmaEs;
use crate::optim::neat::{Neat, NeatParams};
use crate::optim::{Optimizer, Scored};

/// Arguments of `master bench`.
#[derive(Debug, clap::Args)]
pub struct BenchArgs {
    /// Seconds of measurement per figure (CPU time of the simulation ones).
    #[arg(long, default_value_t = 2.0, allow_negative_numbers = true)]
    pub seconds: f64,
    /// Measure the single-thread figures this many times, in turn, and
    /// report each one's lowest (the round least disturbed by other load on
    /// a shared machine), with the lowest, median and highest under
    /// `range` in the JSON.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=1000))]
    pub rounds: u32,
    /// Print one JSON object with every figure as the last line.
    #[arg(long)]
    pub json: bool,
    /// Workers to measure the farm on (with `--workers`), and the local pool.
    #[command(flatten)]
    pub cluster: ClusterArgs,
}

const SEED: u64 = 2009;

/// One controller's simulation figures.
#[derive(Debug, Clone, Copy)]
struct SimFigures {
    ns_per_step: f64,
    us_per_eval: f64,
    steps_per_eval: f64,
}

/// The single-thread figures of one round.
#[derive(Debug, Clone)]
struct Round {
    /// Per controller ([`controllers`]' order): stationary genomes, then
    /// `σ0` genomes.
    sim: Vec<(SimFigures, SimFigures)>,
    cma_us: f64,
    neat_ms: f64,
    prepare_us: f64,
}

/// Measure one round, printing its figures.
fn round_of(seconds: f64) -> Result<Round> {
    let mut sim = Vec::new();
    for (name, controller) in controllers() {
        let f = simulation(controller.clone(), seconds, stationary)
            .with_context(|| format!("benchmarking {name}"))?;
        let g = simulation(controller, seconds / 2.0, genomes)
            .with_context(|| format!("benchmarking {name}"))?;
        println!(
            "  {name:<7} {:>8.1} ns/step  {:>8.1} us/eval  {:>8.0} evals/s/core  (all {:.0} steps/eval simulated); sigma0 genomes: {:.1} us/eval ({:.0} steps/eval before freezing)",
            f.ns_per_step,
            f.us_per_eval,
            1e6 / f.us_per_eval,
            f.steps_per_eval,
            g.us_per_eval,
            g.steps_per_eval
        );
        sim.push((f, g));
    }
    let cma_us = cma_overhead(seconds.min(2.0))?;
    println!("cma-es (n = 200): {cma_us:.2} us/eval (ask + tell, CPU)");
    let neat_ms = neat_generation(seconds.min(4.0))?;
    println!("neat (population 500): {neat_ms:.2} ms/generation (ask + tell, CPU)");
    let prepare_us = prepare_epochs(seconds.min(1.0))?;
    println!("preparing a job's 16 epochs: {prepare_us:.1} us (CPU)");
    Ok(Round {
        sim,
        cma_us,
        neat_ms,
        prepare_us,
    })
}

/// The lowest, median (the lower of the middle two for an even count) and
/// highest of `values`, which must not be empty.
fn spread(values: impl IntoIterator<Item = f64>) -> [f64; 3] {
    let mut v: Vec<f64> = values.into_iter().collect();
    v.sort_by(f64::total_cmp);
    [v[0], v[(v.len() - 1) / 2], v[v.len() - 1]]
}

/// `[lowest, median, highest]`, rounded, as JSON.
fn spread_json(s: [f64; 3]) -> serde_json::Value {
    json!(s.map(round))
}

/// Run the benchmark and print its figures.
pub fn run(args: &BenchArgs) -> Result<()> {
    anyhow::ensure!(
        args.seconds.is_finite() && args.seconds > 0.0,
        "--seconds must be a positive number, got {}",
        args.seconds
    );
    let isa = common::lockstep::Isa::detect();
    println!(
        "simulation: single thread, lockstep lanes ({isa:?}), CPU time per simulated robot-step"
    );
    let mut rounds = Vec::new();
    for r in 0..args.rounds {
        if args.rounds > 1 {
            println!("round {} of {}:", r + 1, args.rounds);
        }
        rounds.push(round_of(args.seconds)?);
    }
    type Map = serde_json::Map<String, serde_json::Value>;
    // One per-controller figure: its lowest per controller, and its range.
    let per_controller = |figure: fn(&(SimFigures, SimFigures)) -> f64| {
        let (mut lowest, mut range) = (Map::new(), Map::new());
        let mut spreads = Vec::new();
        for (c, (name, _)) in controllers().into_iter().enumerate() {
            let s = spread(rounds.iter().map(|r| figure(&r.sim[c])));
            lowest.insert(name.into(), json!(round(s[0])));
            range.insert(name.into(), spread_json(s));
            spreads.push((name, s));
        }
        (lowest, range, spreads)
    };
    let (ns, ns_r, steps) = per_controller(|(f, _)| f.ns_per_step);
    let (us_eval, us_eval_r, evals) = per_controller(|(f, _)| f.us_per_eval);
    let (us_sigma0, us_sigma0_r, sigma0) = per_controller(|(_, g)| g.us_per_eval);
    let per_core: Map = evals
        .iter()
        .map(|(name, s)| ((*name).into(), json!(round(1e6 / s[0]))))
        .collect();
    if args.rounds > 1 {
        println!(
            "over {} rounds (lowest, median, highest; the figures reported are the lowest):",
            args.rounds
        );
        for ((name, step), (_, sigma0)) in steps.iter().zip(&sigma0) {
            println!(
                "  {name:<7} ns/step {:.1}, {:.1}, {:.1}; sigma0 us/eval {:.1}, {:.1}, {:.1}",
                step[0], step[1], step[2], sigma0[0], sigma0[1], sigma0[2]
            );
        }
    }
    let cma = spread(rounds.iter().map(|r| r.cma_us));
    let neat_ms = spread(rounds.iter().map(|r| r.neat_ms));
    let prepare = spread(rounds.iter().map(|r| r.prepare_us));
    if args.rounds > 1 {
        println!(
            "  cma-es us/eval {:.2}, {:.2}, {:.2}; neat ms/generation {:.2}, {:.2}, {:.2}; preparing 16 epochs us {:.1}, {:.1}, {:.1}",
            cma[0], cma[1], cma[2], neat_ms[0], neat_ms[1], neat_ms[2], prepare[0], prepare[1], prepare[2]
        );
    }
    let mut out = json!({
        "machine": machine(),
        "isa": format!("{isa:?}"),
        "rounds": args.rounds,
        "ns_per_step": ns,
        "us_per_eval": us_eval,
        "evals_per_s_per_core": per_core,
        "us_per_eval_sigma0": us_sigma0,
        "cma_overhead_us_per_eval": round(cma[0]),
        "neat_ms_per_generation": round(neat_ms[0]),
        "us_prepare_epochs": round(prepare[0]),
        "range": {
            "ns_per_step": ns_r,
            "us_per_eval": us_eval_r,
            "us_per_eval_sigma0": us_sigma0_r,
            "cma_overhead_us_per_eval": spread_json(cma),
            "neat_ms_per_generation": spread_json(neat_ms),
            "us_prepare_epochs": spread_json(prepare),
        },
    });
    if !args.cluster.workers.is_empty() {
        let mut local = crate::cli::evaluator(&ClusterArgs {
            workers: Vec::new(),
            ..args.cluster.clone()
        })?;
        let mut farm = crate::cli::evaluator(&args.cluster)?;
        // The farm is described after the rounds: before them no worker
        // has been connected to, and its count of ready workers would read 0.
        println!(
            "throughput, in-process ({}) against the farm of --workers, alternating rounds:",
            local.describe()
        );
        let mut workloads = serde_json::Map::new();
        for (i, w) in Workload::ALL.iter().enumerate() {
            let t = w.measure(local.as_mut(), farm.as_mut(), args.seconds)?;
            println!(
                "  {:<34} in-process {:>7.0} evals/s, farm {:>7.0} evals/s, efficiency {:.3} ({} jobs each, {:.2} ms per in-process job{})",
                w.name,
                t.local,
                t.farm,
                t.efficiency(),
                t.jobs,
                t.local_job_ms,
                t.farm_master_cpu_us
                    .map(|m| format!("; the master's CPU {m:.1} us per farmed evaluation"))
                    .unwrap_or_default()
            );
            let master_cpu = t.farm_master_cpu_us.map(round);
            if i == 0 {
                out["local_evals_per_s"] = json!(round(t.local));
                out["cluster_evals_per_s"] = json!(round(t.farm));
                out["cluster_efficiency"] = json!(round(t.efficiency()));
                out["cluster_master_cpu_us_per_eval"] = json!(master_cpu);
            }
            workloads.insert(
                w.name.into(),
                json!({
                    "local_evals_per_s": round(t.local),
                    "cluster_evals_per_s": round(t.farm),
                    "cluster_efficiency": round(t.efficiency()),
                    "local_job_ms": round(t.local_job_ms),
                    "master_cpu_us_per_eval": master_cpu,
                }),
            );
        }
        println!("  the farm: {}", farm.describe());
        for s in farm.stats() {
            println!("  {s}");
        }
        if let Some(l) = load_average() {
            println!("  load average (1 min) at the end: {l:.2}");
        }
        out["cluster_workloads"] = serde_json::Value::Object(workloads);
        out["load_average"] = json!(load_average());
    }
    if args.json {
        println!("{out}");
    }
    Ok(())
}

/// 4 significant digits, for readable JSON.
fn round(v: f64) -> f64 {
    if v == 0.0 || !v.is_finite() {
        return v;
    }
    let scale = 10f64.powi(3 - v.abs().log10().floor() as i32);
    (v * scale).round() / scale
}

fn controllers() -> Vec<(&'static str, ControllerSpec)> {
    vec![
        ("esn100", ControllerSpec::Esn(EsnSpec::default())),
        ("mlp", ControllerSpec::Mlp(MlpSpec::default())),
        ("neat50", ControllerSpec::Neat(neat::NeatSpec::default())),
    ]
}

/// Genomes as an optimiser's first generations draw them: dense genes
/// uniform with the standard deviation of SPEC's `σ0` (0.05 for the ESN,
/// 0.5 for the MLP); NEAT networks of 50 hidden nodes, fan-in 5.
fn genomes(spec: &ControllerSpec, count: usize) -> Vec<Genome> {
    let sigma = match spec {
        ControllerSpec::Esn(_) => 0.05,
        _ => 0.5,
    };
    let half = sigma * 3f64.sqrt();
    (0..count)
        .map(|i| match spec.genome_len() {
            Some(n) => {
                let mut r = rng(SEED, "bench-genome", 0, i as u64);
                Genome::Dense((0..n).map(|_| uniform(&mut r, -half, half)).collect())
            }
            None => Genome::Neat(neat::random_desc(50, 5, i as u64)),
        })
        .collect()
}

/// Genomes whose robots stay still and never collide (ESN readout and MLP
/// output weights 0; NEAT networks of 50 hidden nodes whose output links
/// weigh 0, so the outputs stay at sig(0) = 0.5): every step of every epoch
/// is simulated and the controller does all its work on real sensor
/// readings. The per-step figure of `master bench`.
fn stationary(spec: &ControllerSpec, count: usize) -> Vec<Genome> {
    (0..count)
        .map(|i| match spec.genome_len() {
            Some(n) => Genome::Dense(vec![0.0; n]),
            None => {
                let mut d = neat::random_desc(50, 5, i as u64);
                for l in &mut d.links {
                    if l.to == 9 || l.to == 10 {
                        l.weight = 0.0;
                    }
                }
                Genome::Neat(d)
            }
        })
        .collect()
}

fn simulation(
    controller: ControllerSpec,
    seconds: f64,
    pick: fn(&ControllerSpec, usize) -> Vec<Genome>,
) -> Result<SimFigures> {
    let spec = ExperimentSpec {
        controller,
        ..ExperimentSpec::default()
    };
    let exp = Experiment::new(spec, SEED)?;
    let spec = exp.spec();
    let k = spec.epoch.epochs as usize;
    let genomes = pick(&spec.controller, 16);
    let (mut cpu, mut evals, mut steps, mut round) = (0u64, 0u64, 0u64, 0u64);
    // Fresh mazes every round, as generations have.
    while (cpu as f64) < seconds * 1e9 {
        let descs = epochs(spec, SEED, "bench", round, k);
        let prepared = PreparedEpoch::all(spec, &descs)?;
        let c0 = thread_cpu_ns();
        let out = evaluate_prepared(&exp, &prepared, &genomes)?;
        cpu += thread_cpu_ns().saturating_sub(c0);
        evals += out.len() as u64;
        steps += out
            .iter()
            .flat_map(|e| &e.outcomes)
            .map(|o| u64::from(o.collided_at.unwrap_or(spec.epoch.steps)))
            .sum::<u64>();
        round += 1;
    }
    Ok(SimFigures {
        ns_per_step: cpu as f64 / steps.max(1) as f64,
        us_per_eval: cpu as f64 / 1e3 / evals.max(1) as f64,
        steps_per_eval: steps as f64 / evals.max(1) as f64,
    })
}

/// CMA-ES ask + tell, µs of CPU per evaluation, n = 200.
fn cma_overhead(seconds: f64) -> Result<f64> {
    let n = EsnSpec::default().n * 2;
    let mut cma = CmaEs::builder(vec![0.0; n], 0.05).seed(SEED).build()?;
    let (mut cpu, mut evals) = (0u64, 0u64);
    let mut generation = 0u64;
    while (cpu as f64) < seconds * 1e9 || generation < 20 {
        let c0 = thread_cpu_ns();
        let cands = cma.ask()?;
        let scored: Vec<Scored> = cands
            .iter()
            .enumerate()
            .map(|(i, c)| {
                let f = match &c.genome {
                    Genome::Dense(x) => x
                        .iter()
                        .enumerate()
                        .map(|(j, v)| (j + 1) as f64 * v * v)
                        .sum(),
                    Genome::Neat(_) => 0.0,
                };
                Scored {
                    id: c.id,
                    fitness: f,
                    tie_break: i as u64,
                }
            })
            .collect();
        cma.tell(&scored)?;
        cpu += thread_cpu_ns().saturating_sub(c0);
        evals += scored.len() as u64;
        generation += 1;
        if cma.stop().is_some() {
            cma = CmaEs::builder(vec![0.0; n], 0.05)
                .seed(SEED + generation)
                .build()?;
        }
    }
    Ok(cpu as f64 / 1e3 / evals.max(1) as f64)
}

/// NEAT ask + tell, ms of CPU per generation (population of the `tolman`
/// preset), random fitness.
fn neat_generation(seconds: f64) -> Result<f64> {
    let params = NeatParams::from_preset("tolman", None)?;
    let mut neat = Neat::new(params, 8, 2, SEED)?;
    let (mut cpu, mut gens) = (0u64, 0u64);
    while (cpu as f64) < seconds * 1e9 || gens < 5 {
        let c0 = thread_cpu_ns();
        let cands = neat.ask()?;
        let mut r = rng(SEED, "bench-neat", gens, 0);
        let scored: Vec<Scored> = cands
            .iter()
            .enumerate()
            .map(|(i, c)| Scored {
                id: c.id,
                fitness: uniform(&mut r, 0.0, 10.0),
                tie_break: i as u64,
            })
            .collect();
        neat.tell(&scored)?;
        cpu += thread_cpu_ns().saturating_sub(c0);
        gens += 1;
    }
    Ok(cpu as f64 / 1e6 / gens as f64)
}

/// CPU time to prepare the K = 16 epochs of a default ESN job, µs.
fn prepare_epochs(seconds: f64) -> Result<f64> {
    let spec = ExperimentSpec::default();
    let k = spec.epoch.epochs as usize;
    let (mut cpu, mut jobs) = (0u64, 0u64);
    while (cpu as f64) < seconds * 1e9 || jobs < 10 {
        let descs = epochs(&spec, SEED, "bench-prepare", jobs, k);
        let c0 = thread_cpu_ns();
        std::hint::black_box(PreparedEpoch::all(&spec, &descs)?);
        cpu += thread_cpu_ns().saturating_sub(c0);
        jobs += 1;
    }
    Ok(cpu as f64 / 1e3 / jobs as f64)
}

/// The jobs the farm is measured on against the in-process pool.
#[derive(Debug, Clone, Copy)]
pub struct Workload {
    /// Its name in the output.
    pub name: &'static str,
    /// Genomes per job.
    pub genomes: usize,
    /// Epochs per evaluation (K).
    pub epochs: u32,
}

impl Workload {
    /// The default ESN-100 experiment, 200 `σ0` genomes per job (the first
    /// is the headline `cluster_efficiency`); a CMA-ES generation (λ = 19
    /// at n = 200); 200 genomes on K = 4 (a quarter of the compute).
    pub const ALL: [Workload; 3] = [
        Workload {
            name: "esn100, 200 genomes/job",
            genomes: 200,
            epochs: 16,
        },
        Workload {
            name: "esn100, 19 genomes/job (cma-es)",
            genomes: 19,
            epochs: 16,
        },
        Workload {
            name: "esn100 K=4, 200 genomes/job",
            genomes: 200,
            epochs: 4,
        },
    ];

    /// Alternate rounds of in-process and farm evaluation, `seconds` of
    /// wall time in all for each.
    pub fn measure(
        &self,
        local: &mut dyn Evaluator,
        farm: &mut dyn Evaluator,
        seconds: f64,
    ) -> Result<Throughput> {
        let mut spec = ExperimentSpec::default();
        spec.epoch.epochs = self.epochs;
        let exp = Arc::new(Experiment::new(spec, SEED)?);
        let genomes = genomes(&exp.spec().controller, self.genomes);
        let k = self.epochs as usize;
        let job = |g: u64| EvalJob {
            experiment: exp.clone(),
            epochs: Arc::<[EpochDesc]>::from(epochs(exp.spec(), SEED, "bench", g, k)),
            genomes: genomes.clone(),
            generation: g,
            // As a run's jobs: the next round's epochs, prepared ahead.
            next_epochs: Some(Arc::<[EpochDesc]>::from(epochs(
                exp.spec(),
                SEED,
                "bench",
                g + 1,
                k,
            ))),
        };
        Ok(alternate(local, farm, job, seconds, 8)?)
    }
}

/// Throughputs measured in alternating rounds.
#[derive(Debug, Clone, Copy)]
pub struct Throughput {
    /// In-process evaluations/s (wall time).
    pub local: f64,
    /// Farm evaluations/s (wall time).
    pub farm: f64,
    /// Jobs each evaluator ran (after its warm-up).
    pub jobs: u64,
    /// Wall time of one in-process job, ms.
    pub local_job_ms: f64,
    /// CPU time of this process (all its threads) per evaluation while `b`
    /// (the farm) ran, µs; `None` where it cannot be read.
    pub farm_master_cpu_us: Option<f64>,
}

impl Throughput {
    /// farm / in-process.
    pub fn efficiency(&self) -> f64 {
        self.farm / self.local
    }
}

/// Evaluate `job(1), job(2), ...` on `a` and `b` in `rounds` alternating
/// rounds of `seconds / rounds` each (after one warm-up job on each:
/// connections, experiment upload, batch sizing); evaluations/s of each.
/// Both see the same jobs, so the same work.
pub fn alternate(
    a: &mut dyn Evaluator,
    b: &mut dyn Evaluator,
    job: impl Fn(u64) -> EvalJob,
    seconds: f64,
    rounds: u32,
) -> Result<Throughput, crate::eval::EvalError> {
    a.evaluate(&job(0))?;
    b.evaluate(&job(0))?;
    let per_round = seconds / f64::from(rounds.max(1));
    let (mut ta, mut tb) = (0f64, 0f64);
    let mut cpu_b = Some(0u64);
    let (mut na, mut nb) = (0u64, 0u64);
    let (mut ja, mut jb) = (0u64, 0u64);
    let mut g = 1u64;
    for _ in 0..rounds.max(1) {
        let first = g;
        let start = Instant::now();
        while start.elapsed().as_secs_f64() < per_round || g == first {
            na += a.evaluate(&job(g))?.len() as u64;
            g += 1;
            ja += 1;
        }
        ta += start.elapsed().as_secs_f64();
        // The same jobs on the other evaluator.
        let cpu_start = process_cpu_ns();
        let start = Instant::now();
        for h in first..g {
            nb += b.evaluate(&job(h))?.len() as u64;
            jb += 1;
        }
        tb += start.elapsed().as_secs_f64();
        cpu_b = match (cpu_b, cpu_start, process_cpu_ns()) {
            (Some(sum), Some(s0), Some(s1)) => Some(sum + s1.saturating_sub(s0)),
            _ => None,
        };
    }
    Ok(Throughput {
        local: na as f64 / ta,
        farm: nb as f64 / tb,
        jobs: ja.min(jb),
        local_job_ms: ta / ja.max(1) as f64 * 1e3,
        farm_master_cpu_us: cpu_b.map(|ns| ns as f64 / 1e3 / nb.max(1) as f64),
    })
}

/// The 1-minute load average (Linux), for the record beside the figures.
pub fn load_average() -> Option<f64> {
    std::fs::read_to_string("/proc/loadavg")
        .ok()?
        .split_whitespace()
        .next()?
        .parse()
        .ok()
}

/// CPU model and core count (Linux), for the record.
fn machine() -> String {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let cpuinfo = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    describe_machine(&cpuinfo, cores)
}

/// `"<model name> (family F, model M), N cores"` from `/proc/cpuinfo`'s
/// text. Virtual machines often show a bare model name ("AMD EPYC"), and
/// the family and model tell the generations apart (AMD family 23 model 1
/// is Zen, 49 Zen 2; family 25 model 1 is Zen 3, 17 Zen 4). Without the
/// file: the architecture's name.
fn describe_machine(cpuinfo: &str, cores: usize) -> String {
    let field = |name: &str| {
        cpuinfo
            .lines()
            .take_while(|l| !l.trim().is_empty()) // the first processor only
            .find_map(|l| {
                let (k, v) = l.split_once(':')?;
                (k.trim() == name).then(|| v.trim().to_string())
            })
            .filter(|v| !v.is_empty())
    };
    let model = field("model name").unwrap_or_else(|| std::env::consts::ARCH.to_string());
    let cores = match cores {
        1 => "1 core".to_string(),
        n => format!("{n} cores"),
    };
    match (field("cpu family"), field("model")) {
        (Some(f), Some(m)) => format!("{model} (family {f}, model {m}), {cores}"),
        _ => format!("{model}, {cores}"),
    }
}

/// CPU time of this process so far, ns: the sum over its threads'
/// `/proc/self/task/*/schedstat` (Linux; threads that have ended are not
/// counted, so take differences over a span in which none ends: the
/// farm's and the pool's threads live as long as they do); `None` where
/// that cannot be read.
fn process_cpu_ns() -> Option<u64> {
    let mut sum = 0u64;
    for task in std::fs::read_dir("/proc/self/task").ok()?.flatten() {
        // A thread that ended since the listing has no file left: skip it.
        if let Ok(stat) = std::fs::read_to_string(task.path().join("schedstat")) {
            sum += schedstat_ns(&stat)?;
        }
    }
    Some(sum)
}

/// The CPU time in the text of a `/proc` `schedstat` file (its first
/// field), ns.
fn schedstat_ns(text: &str) -> Option<u64> {
    text.split_whitespace().next()?.parse().ok()
}

/// This thread's CPU time so far, ns (Linux); wall-clock ns elsewhere.
fn thread_cpu_ns() -> u64 {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()
        .and_then(|s| schedstat_ns(&s))
        .unwrap_or_else(|| {
            static START: std::sync::OnceLock<Instant> = std::sync::OnceLock::new();
            START.get_or_init(Instant::now).elapsed().as_nanos() as u64
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn machine_names_the_model_with_its_family_and_model_numbers() {
        let info = "processor\t: 0\nvendor_id\t: AuthenticAMD\ncpu family\t: 23\n\
                    model\t\t: 1\nmodel name\t: AMD EPYC\nstepping\t: 2\n\n\
                    processor\t: 1\ncpu family\t: 99\nmodel\t\t: 98\n\
                    model name\t: Other\n";
        assert_eq!(
            describe_machine(info, 2),
            "AMD EPYC (family 23, model 1), 2 cores"
        );
        // Without the numbers (another architecture's file): the name alone.
        assert_eq!(
            describe_machine("model name\t: Some CPU\n", 4),
            "Some CPU, 4 cores"
        );
        // Without the file: the architecture.
        assert_eq!(
            describe_machine("", 1),
            format!("{}, 1 core", std::env::consts::ARCH)
        );
    }

    #[test]
    fn spread_is_lowest_median_highest_in_any_order() {
        assert_eq!(spread([3.0]), [3.0, 3.0, 3.0]);
        assert_eq!(spread([5.0, 1.0, 4.0]), [1.0, 4.0, 5.0]);
        // An even count takes the lower of the middle two.
        assert_eq!(spread([2.0, 9.0, 1.0, 7.0]), [1.0, 2.0, 9.0]);
    }
}
