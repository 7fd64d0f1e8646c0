//! Statistical tests of CMA-ES on the reference functions, fixed seeds and
//! stated thresholds. The thresholds come from pycma 4.6.0 measured with the
//! same protocol (x0 ~ U[-1,1]^n, σ0 = 0.5, target 1e-8, 21 seeds): median
//! evaluations 1270 (sphere, n = 10), 3780 (ellipsoid, n = 10, condition
//! 1e6), 4995 (rosenbrock, n = 10). Each test takes well under a second in
//! release mode.

use common::Genome;
use master::optim::cma::{CmaOptions, CovarianceMode, RestartOptions};
use master::optim::vickrey::{positional, Vickrey};
use master::optim::{CandidateId, Optimizer};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn sphere(x: &[f64]) -> f64 {
    x.iter().map(|v| v * v).sum()
}

fn ellipsoid(x: &[f64]) -> f64 {
    let n = x.len();
    x.iter()
        .enumerate()
        .map(|(i, v)| 10f64.powf(6.0 * i as f64 / (n - 1) as f64) * v * v)
        .sum()
}

fn rosenbrock(x: &[f64]) -> f64 {
    x.windows(2)
        .map(|w| 100.0 * (w[1] - w[0] * w[0]).powi(2) + (1.0 - w[0]).powi(2))
        .sum()
}

fn rastrigin(x: &[f64]) -> f64 {
    10.0 * x.len() as f64
        + x.iter()
            .map(|v| v * v - 10.0 * (2.0 * std::f64::consts::PI * v).cos())
            .sum::<f64>()
}

/// Evaluations (whole generations) until a raw fitness < 1e-8, or `None`
/// when the optimiser stops or `budget` is spent first.
fn solve(
    opt: &mut dyn Optimizer,
    f: fn(&[f64]) -> f64,
    vickrey: Option<u64>,
    budget: u64,
) -> Option<u64> {
    let mut v = vickrey.map(Vickrey::new);
    let mut evals = 0;
    while opt.stop().is_none() && evals < budget {
        let cands = opt.ask().expect("ask");
        let raw: Vec<(CandidateId, f64)> = cands
            .iter()
            .map(|c| match &c.genome {
                Genome::Dense(x) => (c.id, f(x)),
                Genome::Neat(_) => panic!("CMA-ES must hand out dense genomes"),
            })
            .collect();
        evals += raw.len() as u64;
        if raw.iter().any(|(_, f)| *f < 1e-8) {
            return Some(evals);
        }
        let told = match v.as_mut() {
            Some(v) => v.transform(&raw).expect("finite"),
            None => positional(&raw).expect("finite"),
        };
        opt.tell(&told).expect("tell");
    }
    None
}

fn x0(seed: u64, n: usize, half: f64) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n).map(|_| rng.random_range(-half..half)).collect()
}

fn runs(
    f: fn(&[f64]) -> f64,
    n: usize,
    seeds: u64,
    vickrey: bool,
    budget: u64,
) -> Vec<Option<u64>> {
    (0..seeds)
        .map(|s| {
            let mut es = CmaOptions::new(x0(s, n, 1.0), 0.5)
                .seed(1000 + s)
                .build()
                .unwrap();
            solve(&mut es, f, vickrey.then_some(2000 + s), budget)
        })
        .collect()
}

fn median(v: &[Option<u64>]) -> u64 {
    let mut ok: Vec<u64> = v.iter().flatten().copied().collect();
    ok.sort_unstable();
    ok[ok.len() / 2]
}

/// Sphere n = 10: 11 seeds all succeed within 2,000 evaluations and the
/// median is within +10% of pycma's 1270.
#[test]
fn sphere_n10_all_seeds_within_budget_and_median_near_pycma() {
    let r = runs(sphere, 10, 11, false, 2_000);
    assert!(r.iter().all(Option::is_some), "{r:?}");
    let m = median(&r);
    assert!((1143..=1397).contains(&m), "median {m} vs pycma 1270 ± 10%");
}

/// Ellipsoid n = 10: 7 seeds all succeed within 6,000 evaluations, median
/// within ±10% of pycma's 3780.
#[test]
fn ellipsoid_n10_all_seeds_within_budget_and_median_near_pycma() {
    let r = runs(ellipsoid, 10, 7, false, 6_000);
    assert!(r.iter().all(Option::is_some), "{r:?}");
    let m = median(&r);
    assert!((3402..=4158).contains(&m), "median {m} vs pycma 3780 ± 10%");
}

/// Rosenbrock n = 10: at least 6 of 7 seeds within 10,000 evaluations (the
/// local minimum near x_1 = -1 catches a few per cent of runs in pycma too).
#[test]
fn rosenbrock_n10_most_seeds_within_budget() {
    let r = runs(rosenbrock, 10, 7, false, 10_000);
    let ok = r.iter().flatten().count();
    assert!(ok >= 6, "{r:?}");
    let m = median(&r);
    assert!((4495..=5495).contains(&m), "median {m} vs pycma 4995 ± 10%");
}

/// Vickrey on the sphere n = 10: same budget, and a median at most 5% above
/// the plain run's over the same 11 seeds.
#[test]
fn vickrey_costs_at_most_5_percent_on_sphere_n10() {
    let plain = runs(sphere, 10, 11, false, 2_000);
    let vick = runs(sphere, 10, 11, true, 2_000);
    assert!(vick.iter().all(Option::is_some), "{vick:?}");
    let (mp, mv) = (median(&plain), median(&vick));
    assert!(mv as f64 <= 1.05 * mp as f64, "vickrey {mv} vs plain {mp}");
}

/// Separable mode, sphere n = 100: 3 seeds within 20,000 evaluations and
/// no eigendecomposition.
#[test]
fn separable_sphere_n100_within_budget() {
    for s in 0..3 {
        let mut es = CmaOptions::new(x0(s, 100, 1.0), 0.5)
            .seed(s)
            .covariance(CovarianceMode::Separable)
            .build()
            .unwrap();
        let r = solve(&mut es, sphere, None, 20_000);
        assert!(r.is_some(), "seed {s}");
        assert_eq!(es.eigendecompositions(), 0);
    }
}

/// IPOP on rastrigin n = 5 from U[-5,5]^5, σ0 = 2: 3 seeds all reach 1e-8
/// within 100,000 evaluations (a single run mostly fails).
#[test]
fn ipop_rastrigin_n5_within_budget() {
    for s in 0..3 {
        let base = CmaOptions::new(x0(s, 5, 5.0), 2.0)
            .seed(s)
            .max_evaluations(100_000);
        let mut r = RestartOptions::ipop(base)
            .x0_box(-5.0, 5.0)
            .build()
            .unwrap();
        let e = solve(&mut r, rastrigin, None, 100_000);
        assert!(
            e.is_some(),
            "seed {s} failed after {} restarts",
            r.restarts()
        );
    }
}

/// BIPOP on rastrigin n = 5: 3 seeds within 100,000 evaluations.
#[test]
fn bipop_rastrigin_n5_within_budget() {
    for s in 0..3 {
        let base = CmaOptions::new(x0(s, 5, 5.0), 2.0)
            .seed(s)
            .max_evaluations(100_000);
        let mut r = RestartOptions::bipop(base)
            .x0_box(-5.0, 5.0)
            .build()
            .unwrap();
        let e = solve(&mut r, rastrigin, None, 100_000);
        assert!(
            e.is_some(),
            "seed {s} failed after {} restarts",
            r.restarts()
        );
    }
}

/// Ellipsoid n = 40 (the covariance update runs in two column panels of the
/// lower triangle): 2 seeds reach 1e-8 within 70,000 evaluations (measured
/// median of 5 seeds: 48,540).
#[test]
fn ellipsoid_n40_within_budget() {
    let r = runs(ellipsoid, 40, 2, false, 70_000);
    assert!(r.iter().all(Option::is_some), "{r:?}");
}
