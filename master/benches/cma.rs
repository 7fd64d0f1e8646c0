//! Ask + tell overhead of CMA-ES per evaluation, at n = 200 and n = 1000.
//!
//! One iteration is one generation (ask, a sphere evaluation that costs
//! `O(n)` per candidate, tell); criterion's throughput is in evaluations, so
//! the time per evaluation is `1 / thrpt`. The lazy eigendecomposition runs
//! at its normal rate inside the measurement, so its cost is amortised as in
//! a real run. The state is warmed up for some generations first so that
//! `C` is no longer the identity.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use master::optim::cma::{CmaEs, CmaOptions, CovarianceMode};
use master::optim::vickrey::positional;
use master::optim::Optimizer;

fn generation(es: &mut CmaEs, raw: &mut Vec<(master::optim::CandidateId, f64)>) {
    let cands = es.ask().expect("ask");
    raw.clear();
    for c in &cands {
        let common::Genome::Dense(x) = &c.genome else {
            unreachable!("CMA-ES hands out dense genomes")
        };
        // A mildly ill-conditioned quadratic, so that C keeps changing.
        let f: f64 = x
            .iter()
            .enumerate()
            .map(|(i, v)| (1.0 + i as f64 / x.len() as f64) * v * v)
            .sum();
        raw.push((c.id, f));
    }
    es.tell(&positional(raw).expect("finite")).expect("tell");
}

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("cma_ask_tell");
    group.sample_size(20);
    for &(n, mode, factor, label) in &[
        (200usize, CovarianceMode::Full, 1.0, "full_pycma_gap"),
        (200, CovarianceMode::Full, 10.0, "full_gap_x10"),
        (200, CovarianceMode::Separable, 1.0, "separable"),
        (1000, CovarianceMode::Full, 1.0, "full_pycma_gap"),
        (1000, CovarianceMode::Full, 10.0, "full_gap_x10"),
        (1000, CovarianceMode::Separable, 1.0, "separable"),
    ] {
        let mut es = CmaOptions::new(vec![1.0; n], 0.5)
            .seed(1)
            .covariance(mode)
            .eigen_gap_factor(factor)
            .tol_fun(0.0)
            .tol_x(0.0)
            .tol_stagnation(0)
            .build()
            .expect("valid options");
        let mut raw = Vec::new();
        for _ in 0..20 {
            generation(&mut es, &mut raw);
        }
        group.throughput(Throughput::Elements(es.population_size() as u64));
        group.bench_with_input(BenchmarkId::new(label, n), &n, |b, _| {
            b.iter(|| generation(&mut es, &mut raw))
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
