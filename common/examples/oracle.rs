//! The oracle controller on fresh stochastic mazes (SPEC defaults).
//!
//! ```sh
//! cargo run --release -p common --example oracle -- --epochs 1000 [--seed 1] [--fixed] [--spec FILE]
//! ```
//! Prints a summary, then as its last line
//! `success=<fraction> stay=<fraction> mean_time=<steps>`.

use std::process::ExitCode;

use common::epoch::{epochs, PreparedEpoch};
use common::eval::evaluate_controller;
use common::oracle::Oracle;
use common::seeds::TAG_TEST;
use common::spec::{ExperimentSpec, MazeKind};

struct Args {
    epochs: usize,
    seed: u64,
    fixed: bool,
    spec: Option<String>,
}

fn parse() -> Result<Args, String> {
    let mut a = Args {
        epochs: 1000,
        seed: 1,
        fixed: false,
        spec: None,
    };
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        let mut value = |name: &str| it.next().ok_or(format!("{name} needs a value"));
        match flag.as_str() {
            "--epochs" => {
                let v = value("--epochs")?;
                a.epochs = v
                    .parse()
                    .map_err(|_| format!("--epochs: not a count: {v}"))?;
                if a.epochs == 0 {
                    return Err("--epochs must be at least 1".into());
                }
            }
            "--seed" => {
                let v = value("--seed")?;
                a.seed = v.parse().map_err(|_| format!("--seed: not a u64: {v}"))?;
            }
            "--fixed" => a.fixed = true,
            "--spec" => a.spec = Some(value("--spec")?),
            "-h" | "--help" => {
                return Err("usage: oracle [--epochs N] [--seed S] [--fixed] [--spec FILE]".into())
            }
            other => return Err(format!("unknown argument {other} (try --help)")),
        }
    }
    Ok(a)
}

fn run() -> Result<(), String> {
    let args = parse()?;
    let mut spec = match &args.spec {
        Some(path) => {
            let text = std::fs::read_to_string(path).map_err(|e| format!("{path}: {e}"))?;
            ExperimentSpec::from_toml_str(&text).map_err(|e| format!("{path}: {e}"))?
        }
        None => ExperimentSpec::default(),
    };
    if args.fixed {
        spec.maze.kind = MazeKind::Fixed;
    }
    spec.validate().map_err(|e| e.to_string())?;

    let descs = epochs(&spec, args.seed, TAG_TEST, 0, args.epochs);
    let prepared = PreparedEpoch::all(&spec, &descs).map_err(|e| e.to_string())?;
    let mut oracle = Oracle::new(&spec);
    let eval = evaluate_controller(&spec, &prepared, &mut oracle);

    let n = eval.outcomes.len() as f64;
    let times: Vec<f64> = eval
        .outcomes
        .iter()
        .filter_map(|o| o.reached_at.map(f64::from))
        .collect();
    let count = |f: &dyn Fn(&common::EpochOutcome) -> bool| {
        eval.outcomes.iter().filter(|o| f(o)).count() as f64 / n
    };
    let success = times.len() as f64 / n;
    let stay = count(&|o| o.stayed);
    let direct = count(&|o| o.direct);
    let collided = count(&|o| o.collided_at.is_some());
    let mean_time = if times.is_empty() {
        f64::NAN
    } else {
        times.iter().sum::<f64>() / times.len() as f64
    };
    let sd_time = if times.len() > 1 {
        (times.iter().map(|t| (t - mean_time).powi(2)).sum::<f64>() / (times.len() - 1) as f64)
            .sqrt()
    } else {
        0.0
    };
    let (min_t, max_t) = times
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &t| {
            (a.min(t), b.max(t))
        });
    println!(
        "maze={:?} epochs={} seed={} fitness({:?})={:.4}",
        spec.maze.kind, args.epochs, args.seed, spec.fitness.kind, eval.fitness
    );
    println!(
        "direct={direct:.3} collided={collided:.3} time_sd={sd_time:.2} time_min={min_t} time_max={max_t}"
    );
    println!("success={success:.3} stay={stay:.3} mean_time={mean_time:.1}");
    Ok(())
}

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("oracle: {e}");
            ExitCode::FAILURE
        }
    }
}
