//! XOR with NEAT, as in Stanley and Miikkulainen (2002), section 4.1.
//!
//! ```sh
//! cargo run --release -p master --example neat_xor -- --runs 100 [--seed 1] [--preset stanley2002] [--set 'key = value']...
//! ```
//!
//! Population 150 (the preset's), networks with 2 inputs + bias and 1
//! output, fitness `(4 - Σ|error|)²` over the four patterns, solved when
//! every output is on the right side of 0.5 (`< 0.5` for a 0, `>= 0.5` for a
//! 1, as NEAT 1.2's XOR experiment), at most 300 generations.
//!
//! The optimiser minimises: it is told `F = 1/(4 - Σ|error|)² - 1`, so that
//! the fitness NEAT maximises internally, `1/(1+F)`, is exactly the paper's
//! `(4 - Σ|error|)²`.
//!
//! Evaluation: each pattern starts from a reset network. A feed-forward
//! network computes its output in one step under the phenotype's semantics;
//! a network with a cycle (none appear with the preset's
//! `recurrent_link_prob = 0`) is stepped [`RECURRENT_STEPS`] times on the
//! same input and its last output is used.
//!
//! Counting: a run that solves XOR in its `g`-th evaluated generation (the
//! initial population is the first) is charged `150 × g` evaluations, the
//! whole solving generation included. The hidden nodes reported are those
//! of the first solving network in that generation's candidate order.

use std::process::ExitCode;

use common::{Genome, NeatLimits, NeatNetwork};
use master::optim::neat::{Neat, NeatParams};
use master::optim::{Optimizer, Scored};

/// Steps per pattern for a network that has a cycle.
const RECURRENT_STEPS: usize = 10;
const MAX_GENERATIONS: u64 = 300;
const PATTERNS: [([f32; 2], f32); 4] = [
    ([0.0, 0.0], 0.0),
    ([0.0, 1.0], 1.0),
    ([1.0, 0.0], 1.0),
    ([1.0, 1.0], 0.0),
];

struct Args {
    runs: usize,
    seed: u64,
    preset: String,
    /// TOML lines overriding preset values.
    overrides: Vec<String>,
}

fn parse_args() -> Result<Args, String> {
    let mut args = Args {
        runs: 10,
        seed: 1,
        preset: "stanley2002".into(),
        overrides: Vec::new(),
    };
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        let value = it.next().ok_or_else(|| format!("{flag} needs a value"))?;
        match flag.as_str() {
            "--runs" => args.runs = value.parse().map_err(|e| format!("--runs {value}: {e}"))?,
            "--seed" => args.seed = value.parse().map_err(|e| format!("--seed {value}: {e}"))?,
            "--preset" => args.preset = value,
            "--set" => args.overrides.push(value),
            _ => {
                return Err(format!(
                    "unknown flag {flag} (use --runs, --seed, --preset, --set 'key = value')"
                ))
            }
        }
    }
    Ok(args)
}

/// (sum of absolute errors, solved) for one network.
fn evaluate(net: &mut NeatNetwork, cyclic: bool) -> (f32, bool) {
    let mut error = 0.0;
    let mut solved = true;
    let mut out = [0.0f32];
    for (input, target) in PATTERNS {
        net.reset();
        let steps = if cyclic { RECURRENT_STEPS } else { 1 };
        for _ in 0..steps {
            net.step(&input, &mut out);
        }
        error += (out[0] - target).abs();
        solved &= (out[0] >= 0.5) == (target == 1.0);
    }
    (error, solved)
}

/// Evaluations and hidden nodes of the solution, or `None` on failure.
fn run(params: &NeatParams, seed: u64) -> Result<Option<(u64, usize)>, String> {
    let mut neat = Neat::new(params.clone(), 2, 1, seed).map_err(|e| e.to_string())?;
    let limits = NeatLimits::default();
    for generation in 1..=MAX_GENERATIONS {
        let cands = neat.ask().map_err(|e| e.to_string())?;
        let mut scored = Vec::with_capacity(cands.len());
        let mut solution = None;
        for (k, c) in cands.iter().enumerate() {
            let Genome::Neat(desc) = &c.genome else {
                return Err("NEAT handed out a non-NEAT genome".into());
            };
            let mut net = NeatNetwork::from_desc(desc, 2, 1, &limits).map_err(|e| e.to_string())?;
            let cyclic = neat.genome(c.id).is_some_and(|g| g.has_cycle());
            let (error, solved) = evaluate(&mut net, cyclic);
            if solved && solution.is_none() {
                solution = Some(net.hidden_nodes());
            }
            let paper_fitness = f64::from(4.0 - error).powi(2);
            let told = if paper_fitness > 0.0 {
                1.0 / paper_fitness - 1.0
            } else {
                f64::MAX
            };
            scored.push(Scored {
                id: c.id,
                fitness: told,
                tie_break: k as u64,
            });
        }
        if let Some(hidden) = solution {
            return Ok(Some((generation * cands.len() as u64, hidden)));
        }
        neat.tell(&scored).map_err(|e| e.to_string())?;
    }
    Ok(None)
}

fn main() -> ExitCode {
    let args = match parse_args() {
        Ok(a) => a,
        Err(e) => {
            eprintln!("neat_xor: {e}");
            return ExitCode::from(2);
        }
    };
    let overrides: toml::Table = match toml::from_str(&args.overrides.join("\n")) {
        Ok(t) => t,
        Err(e) => {
            eprintln!("neat_xor: --set: {e}");
            return ExitCode::from(2);
        }
    };
    let params = match NeatParams::from_preset(&args.preset, Some(&overrides)) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("neat_xor: {e}");
            return ExitCode::from(2);
        }
    };
    let mut evals = Vec::new();
    let mut hidden = Vec::new();
    for r in 0..args.runs {
        let seed = args.seed + r as u64;
        match run(&params, seed) {
            Ok(Some((e, h))) => {
                println!("run {r} seed {seed}: solved evals={e} hidden={h}");
                evals.push(e as f64);
                hidden.push(h as f64);
            }
            Ok(None) => println!("run {r} seed {seed}: FAILED after {MAX_GENERATIONS} generations"),
            Err(e) => {
                eprintln!("neat_xor: run {r}: {e}");
                return ExitCode::FAILURE;
            }
        }
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
    let m = mean(&evals);
    let sd = if evals.len() > 1 {
        (evals.iter().map(|e| (e - m).powi(2)).sum::<f64>() / (evals.len() - 1) as f64).sqrt()
    } else {
        0.0
    };
    println!(
        "solved={}/{} mean_evals={:.0} sd_evals={:.0} mean_hidden={:.2}",
        evals.len(),
        args.runs,
        m,
        sd,
        mean(&hidden)
    );
    ExitCode::SUCCESS
}
