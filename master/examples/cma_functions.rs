//! Holds our CMA-ES against pycma on the classic test functions.
//!
//! ```sh
//! cargo run --release -p master --example cma_functions -- \
//!     --function sphere --dim 10 --seeds 21 [--ipop] [--vickrey]
//! ```
//!
//! Protocol (the same as the pycma script it is compared with): run `k`
//! seeds; `x0 ~ U[-1,1]^n`, `σ0 = 0.5` (rastrigin: IPOP from `U[-5,5]^n`,
//! `σ0 = 2`, restarts drawing a fresh `x0` from that box); a run succeeds
//! when the best raw fitness of a generation is `< 1e-8`, and its cost is the
//! number of evaluations up to the end of that generation. A run that stops
//! (a local minimum, a stall) or spends `--max-evals` fails. The last line
//! is `success=<s>/<k> median_evals=<m>` (median over the successful runs).

use clap::{Parser, ValueEnum};
use common::Genome;
use master::optim::cma::{CmaOptions, RestartOptions};
use master::optim::vickrey::{positional, Vickrey};
use master::optim::{CandidateId, Optimizer};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

type Result<T> = std::result::Result<T, Box<dyn std::error::Error>>;

#[derive(Debug, Clone, Copy, ValueEnum)]
enum Function {
    Sphere,
    Ellipsoid,
    Rosenbrock,
    Rastrigin,
}

#[derive(Debug, Parser)]
#[command(about = "CMA-ES on sphere/ellipsoid/rosenbrock/rastrigin, pycma's protocol")]
struct Args {
    #[arg(long, value_enum)]
    function: Function,
    /// Dimension n.
    #[arg(long)]
    dim: usize,
    /// Number of seeds (runs), seeds 0..k.
    #[arg(long, default_value_t = 21)]
    seeds: u64,
    /// IPOP restarts (always on for rastrigin).
    #[arg(long)]
    ipop: bool,
    /// Vickrey thresholding of the told fitness.
    #[arg(long)]
    vickrey: bool,
    /// Evaluation budget per run.
    #[arg(long, default_value_t = 2_000_000)]
    max_evals: u64,
    /// Multiplier on pycma's lazy eigendecomposition gap (default: the
    /// library's default).
    #[arg(long)]
    eigen_gap_factor: Option<f64>,
    /// Target fitness (strict).
    #[arg(long, default_value_t = 1e-8)]
    target: f64,
}

fn evaluate(f: Function, x: &[f64]) -> f64 {
    let n = x.len();
    match f {
        Function::Sphere => x.iter().map(|v| v * v).sum(),
        Function::Ellipsoid => x
            .iter()
            .enumerate()
            .map(|(i, v)| {
                let e = if n > 1 {
                    6.0 * i as f64 / (n - 1) as f64
                } else {
                    0.0
                };
                10f64.powf(e) * v * v
            })
            .sum(),
        Function::Rosenbrock => x
            .windows(2)
            .map(|w| 100.0 * (w[1] - w[0] * w[0]).powi(2) + (1.0 - w[0]).powi(2))
            .sum(),
        Function::Rastrigin => {
            10.0 * n as f64
                + x.iter()
                    .map(|v| v * v - 10.0 * (2.0 * std::f64::consts::PI * v).cos())
                    .sum::<f64>()
        }
    }
}

/// One run: `Some(evaluations)` on success.
fn run(args: &Args, seed: u64) -> Result<Option<u64>> {
    let n = args.dim;
    let rastrigin = matches!(args.function, Function::Rastrigin);
    let (box_half, sigma0) = if rastrigin { (5.0, 2.0) } else { (1.0, 0.5) };
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let x0: Vec<f64> = (0..n)
        .map(|_| rng.random_range(-box_half..box_half))
        .collect();
    let mut base = CmaOptions::new(x0, sigma0)
        .seed(seed.wrapping_add(1_000))
        .max_evaluations(args.max_evals);
    if let Some(f) = args.eigen_gap_factor {
        base = base.eigen_gap_factor(f);
    }
    let mut opt: Box<dyn Optimizer> = if args.ipop || rastrigin {
        Box::new(
            RestartOptions::ipop(base)
                .x0_box(-box_half, box_half)
                .build()?,
        )
    } else {
        Box::new(base.build()?)
    };
    let mut vickrey = args.vickrey.then(|| Vickrey::new(seed.wrapping_add(2_000)));
    let mut evals = 0u64;
    while opt.stop().is_none() {
        let cands = opt.ask()?;
        let mut best = f64::INFINITY;
        let raw: Vec<(CandidateId, f64)> = cands
            .iter()
            .map(|c| {
                let Genome::Dense(x) = &c.genome else {
                    unreachable!("CMA-ES hands out dense genomes")
                };
                let f = evaluate(args.function, x);
                best = best.min(f);
                (c.id, f)
            })
            .collect();
        evals += raw.len() as u64;
        if best < args.target {
            return Ok(Some(evals));
        }
        let told = match vickrey.as_mut() {
            Some(v) => v.transform(&raw)?,
            None => positional(&raw)?,
        };
        opt.tell(&told)?;
    }
    Ok(None)
}

fn main() -> Result<()> {
    let args = Args::parse();
    if args.dim == 0 {
        return Err("--dim must be >= 1".into());
    }
    let mut successes = Vec::new();
    for seed in 0..args.seeds {
        let r = run(&args, seed)?;
        match r {
            Some(e) => {
                println!("seed={seed} success evals={e}");
                successes.push(e);
            }
            None => println!("seed={seed} failure"),
        }
    }
    successes.sort_unstable();
    let m = successes.len();
    let median = match m {
        0 => "nan".to_string(),
        _ if m % 2 == 1 => successes[m / 2].to_string(),
        _ => format!("{}", (successes[m / 2 - 1] + successes[m / 2]) / 2),
    };
    println!(
        "success={}/{} median_evals={median}",
        successes.len(),
        args.seeds
    );
    Ok(())
}
