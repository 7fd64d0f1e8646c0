//! Lockstep fast path against the reference, one robot-step per controller,
//! single-threaded: `cargo run --release -p common --example bench_lockstep`.
//!
//! For each controller, evaluates a fixed set of random genomes on one
//! generation's `K = 16` epochs, alternating the reference
//! ([`common::eval::evaluate_controller`]) and the lockstep path
//! ([`common::lockstep::evaluate_lockstep`]) in rounds of about 0.1 s each
//! so that machine load affects both alike, and prints
//!
//! `controller=<name> ref_ns_per_step=<f> lockstep_ns_per_step=<f> speedup=<f> isa=<..>`
//!
//! ns are this thread's CPU time (`/proc/thread-self/schedstat`) per
//! robot-step actually simulated (steps after a freeze are not counted).

use std::time::Instant;

use common::controller::{build, esn::EsnSpec, mlp::MlpSpec, neat, ControllerSpec};
use common::epoch::{epochs, PreparedEpoch};
use common::eval::evaluate_controller;
use common::lockstep::{build_lanes, evaluate_lockstep, Isa, LaneContext};
use common::seeds::{rng, uniform};
use common::{Experiment, ExperimentSpec, Genome};

const RUN_SEED: u64 = 2009;

fn main() -> anyhow::Result<()> {
    let seconds: f64 = match std::env::args().nth(1).as_deref() {
        Some("--seconds") => std::env::args()
            .nth(2)
            .ok_or_else(|| anyhow::anyhow!("--seconds needs a value"))?
            .parse()?,
        Some(other) => anyhow::bail!("unknown argument {other:?} (expected --seconds <f>)"),
        None => 2.0,
    };
    let isa = Isa::detect();
    let cases: Vec<(&str, ControllerSpec)> = vec![
        ("esn100", ControllerSpec::Esn(EsnSpec::default())),
        ("mlp", ControllerSpec::Mlp(MlpSpec::default())),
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
        let genomes: Vec<Genome> = (0..8)
            .map(|i| match spec.controller.genome_len() {
                Some(n) => {
                    let mut r = rng(RUN_SEED, "bench-genome", 0, i as u64);
                    Genome::Dense((0..n).map(|_| uniform(&mut r, -0.5, 0.5)).collect())
                }
                None => Genome::Neat(neat::random_desc(50, 5, i as u64)),
            })
            .collect();
        let lane_ctx = LaneContext::new(&spec.controller, exp.context())?;
        let (mut ref_ns, mut lane_ns, mut ref_steps, mut lane_steps) = (0u64, 0u64, 0u64, 0u64);
        let start = Instant::now();
        while start.elapsed().as_secs_f64() < seconds {
            let c0 = cpu_ns();
            for g in &genomes {
                let mut c = build(&spec.controller, exp.context(), g)?;
                let e = evaluate_controller(spec, &prepared, c.as_mut());
                ref_steps += simulated(&e, spec.epoch.steps);
            }
            let c1 = cpu_ns();
            for g in &genomes {
                let mut c = build_lanes(&spec.controller, exp.context(), &lane_ctx, g, isa)?;
                let e = evaluate_lockstep(spec, &prepared, c.as_mut());
                lane_steps += simulated(&e, spec.epoch.steps);
            }
            let c2 = cpu_ns();
            ref_ns += c1 - c0;
            lane_ns += c2 - c1;
        }
        let r = ref_ns as f64 / ref_steps as f64;
        let l = lane_ns as f64 / lane_steps as f64;
        println!(
            "controller={name} ref_ns_per_step={r:.1} lockstep_ns_per_step={l:.1} speedup={:.2} isa={isa:?}",
            r / l
        );
    }
    Ok(())
}

fn simulated(e: &common::GenomeEval, steps: u32) -> u64 {
    e.outcomes
        .iter()
        .map(|o| u64::from(o.collided_at.unwrap_or(steps)))
        .sum()
}

/// This thread's CPU time so far, ns (Linux; wall-clock ns elsewhere).
fn cpu_ns() -> u64 {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()
        .and_then(|s| s.split_whitespace().next()?.parse().ok())
        .unwrap_or_else(|| {
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.as_nanos() as u64)
        })
}
