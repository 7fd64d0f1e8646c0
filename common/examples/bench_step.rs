//! Speed of one robot-step (sensors + controller + move) per controller,
//! single-threaded: `cargo run --release -p common --example bench_step`.
//!
//! For each controller it evaluates a fixed set of random genomes on the
//! `K = 16` epochs of one generation (the production path:
//! [`common::eval::evaluate_controller`] over [`common::epoch::run_epoch`]),
//! repeating until about `--seconds` of wall time, and prints
//!
//! `controller=<name> ns_per_step=<f> sim_steps=<n> ctrl_ns_per_step=<f>`
//!
//! `ns_per_step` is this thread's CPU time (Linux `/proc/thread-self/schedstat`,
//! so that other processes on a busy machine inflate it less; wall time
//! where that file is missing) divided by the robot-steps actually simulated
//! (an epoch stops simulating at a collision: those frozen steps are not
//! counted); `wall_ns_per_step` is the same with wall time;
//! `ctrl_ns_per_step` is the controller's `step` alone on random sensor
//! readings (CPU time).

use std::hint::black_box;
use std::time::Instant;

use common::controller::{build, esn::EsnSpec, mlp::MlpSpec, neat, Controller, ControllerSpec};
use common::epoch::{epochs, run_epoch, PreparedEpoch};
use common::seeds::{rng, uniform};
use common::{Experiment, ExperimentSpec, Genome};

const RUN_SEED: u64 = 2009;

fn main() -> anyhow::Result<()> {
    let mut seconds = 2.0f64;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--seconds" => {
                seconds = args
                    .next()
                    .ok_or_else(|| anyhow::anyhow!("--seconds needs a value"))?
                    .parse()?
            }
            other => anyhow::bail!("unknown argument {other:?} (expected --seconds <f>)"),
        }
    }
    let esn = |n: usize| {
        ControllerSpec::Esn(EsnSpec {
            n,
            ..EsnSpec::default()
        })
    };
    let cases: Vec<(&str, ControllerSpec)> = vec![
        ("mlp", ControllerSpec::Mlp(MlpSpec::default())),
        ("esn50", esn(50)),
        ("esn100", esn(100)),
        ("esn200", esn(200)),
        ("neat50", ControllerSpec::Neat(neat::NeatSpec::default())),
    ];
    for (name, controller) in cases {
        let spec = ExperimentSpec {
            controller,
            ..ExperimentSpec::default()
        };
        let exp = Experiment::new(spec, RUN_SEED)?;
        let spec = exp.spec();
        let k = spec.epoch.epochs as usize;
        let prepared = PreparedEpoch::all(spec, &epochs(spec, RUN_SEED, "bench", 0, k))?;
        let genomes = random_genomes(&spec.controller, 8);
        let mut controllers: Vec<Box<dyn Controller + Send>> = genomes
            .iter()
            .map(|g| build(&spec.controller, exp.context(), g))
            .collect::<Result<_, _>>()?;

        let (mut steps, mut elapsed) = (0u64, 0.0f64);
        let start = Instant::now();
        let cpu0 = cpu_ns();
        while elapsed < seconds {
            for c in controllers.iter_mut() {
                for e in &prepared {
                    let out = run_epoch(spec, e, c.as_mut(), None);
                    steps += u64::from(out.collided_at.unwrap_or(spec.epoch.steps));
                }
            }
            elapsed = start.elapsed().as_secs_f64();
        }
        let wall_ns = elapsed * 1e9 / steps as f64;
        let ns_per_step = match (cpu0, cpu_ns()) {
            (Some(a), Some(b)) => (b - a) as f64 / steps as f64,
            _ => wall_ns,
        };

        let ctrl_ns = controller_only(controllers[0].as_mut(), seconds / 4.0);
        println!(
            "controller={name} ns_per_step={ns_per_step:.1} wall_ns_per_step={wall_ns:.1} sim_steps={steps} ctrl_ns_per_step={ctrl_ns:.1}"
        );
    }
    Ok(())
}

/// Genomes that move the robot without all crashing at once: dense genes
/// uniform in [-0.5, 0.5); NEAT networks of 50 hidden nodes, fan-in 5.
fn random_genomes(spec: &ControllerSpec, count: usize) -> Vec<Genome> {
    (0..count)
        .map(|i| match spec.genome_len() {
            Some(n) => {
                let mut r = rng(RUN_SEED, "bench-genome", 0, i as u64);
                Genome::Dense((0..n).map(|_| uniform(&mut r, -0.5, 0.5)).collect())
            }
            None => Genome::Neat(neat::random_desc(50, 5, i as u64)),
        })
        .collect()
}

/// This thread's CPU time so far, ns (Linux), if available.
fn cpu_ns() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    s.split_whitespace().next()?.parse().ok()
}

/// ns (CPU time, else wall) per `step` of the controller alone on
/// pre-drawn random readings.
fn controller_only(c: &mut dyn Controller, seconds: f64) -> f64 {
    let mut r = rng(RUN_SEED, "bench-sensors", 0, 0);
    let inputs: Vec<[f32; 8]> = (0..1024)
        .map(|_| std::array::from_fn(|_| uniform(&mut r, 0.0, 1.0) as f32))
        .collect();
    let mut wheels = [0.0f32; 2];
    let (mut n, start, cpu0) = (0u64, Instant::now(), cpu_ns());
    loop {
        c.reset();
        for s in &inputs {
            c.step(black_box(s), &mut wheels);
        }
        black_box(&wheels);
        n += inputs.len() as u64;
        let wall = start.elapsed().as_secs_f64();
        if wall >= seconds {
            return match (cpu0, cpu_ns()) {
                (Some(a), Some(b)) => (b - a) as f64 / n as f64,
                _ => wall * 1e9 / n as f64,
            };
        }
    }
}
