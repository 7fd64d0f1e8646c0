//! Ask + tell overhead of CMA-ES per evaluation, at n = 200 and n = 1000.
//!
//! One iteration is one generation (ask, an `O(n)` quadratic per
//! candidate, tell); the reported time is the *CPU time of the benchmark
//! thread* (`CLOCK_THREAD_CPUTIME_ID`), so that a loaded machine does not
//! inflate it, and the throughput is in evaluations: time per evaluation is
//! `1 / thrpt`. The lazy eigendecomposition runs at its normal rate inside
//! the measurement, so its cost is amortised as in a real run. The state is
//! warmed up for 20 generations first. `eigen/nalgebra/<n>` times one
//! nalgebra symmetric eigendecomposition, `eigen/ours/<n>` CMA-ES's (the
//! same bits, compiled for the CPU). `gemm/<impl>/<shape>` times CMA-ES's
//! two matrix products (throughput in multiply-adds), ours against
//! nalgebra's (matrixmultiply, fused where the CPU can).

use std::time::Duration;

use common::lockstep::Isa;
use criterion::measurement::{Measurement, ValueFormatter};
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use master::optim::cma::eigen::symmetric_eigen;
use master::optim::cma::gemm::gemm_mat;
use master::optim::cma::{CmaEs, CmaOptions, CovarianceMode};
use master::optim::vickrey::positional;
use master::optim::{CandidateId, Optimizer};
use nalgebra::{DMatrix, SymmetricEigen};

#[repr(C)]
struct Timespec {
    tv_sec: i64,
    tv_nsec: i64,
}

extern "C" {
    fn clock_gettime(clock: i32, tp: *mut Timespec) -> i32;
}

const CLOCK_THREAD_CPUTIME_ID: i32 = 3;

fn thread_cpu_time() -> Duration {
    let mut ts = Timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; the call only writes it.
    let rc = unsafe { clock_gettime(CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    assert_eq!(rc, 0, "clock_gettime(CLOCK_THREAD_CPUTIME_ID) failed");
    Duration::new(ts.tv_sec as u64, ts.tv_nsec as u32)
}

/// Thread CPU time as a criterion measurement.
struct CpuTime;

impl Measurement for CpuTime {
    type Intermediate = Duration;
    type Value = Duration;
    fn start(&self) -> Duration {
        thread_cpu_time()
    }
    fn end(&self, i: Duration) -> Duration {
        thread_cpu_time().saturating_sub(i)
    }
    fn add(&self, a: &Duration, b: &Duration) -> Duration {
        *a + *b
    }
    fn zero(&self) -> Duration {
        Duration::ZERO
    }
    fn to_f64(&self, v: &Duration) -> f64 {
        v.as_nanos() as f64
    }
    fn formatter(&self) -> &dyn ValueFormatter {
        criterion::measurement::WallTime.formatter()
    }
}

fn generation(es: &mut CmaEs, raw: &mut Vec<(CandidateId, f64)>) {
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

fn bench(c: &mut Criterion<CpuTime>) {
    let mut group = c.benchmark_group("cma_ask_tell");
    group.sample_size(10);
    for &(n, mode, factor, label) in &[
        (200usize, CovarianceMode::Full, 1.0, "full_pycma_gap"),
        (200, CovarianceMode::Full, 20.0, "full_default_gap_x20"),
        (200, CovarianceMode::Separable, 1.0, "separable"),
        (1000, CovarianceMode::Full, 1.0, "full_pycma_gap"),
        (1000, CovarianceMode::Full, 20.0, "full_default_gap_x20"),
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

    let mut group = c.benchmark_group("eigen");
    group.sample_size(10);
    for n in [200usize, 1000] {
        let a = DMatrix::<f64>::from_fn(n, n, |i, j| ((i * 7 + j * 13) % 17) as f64 / 17.0);
        let spd = &a * a.transpose() + DMatrix::<f64>::identity(n, n);
        group.bench_with_input(BenchmarkId::new("nalgebra", n), &n, |b, _| {
            b.iter(|| SymmetricEigen::new(spd.clone()))
        });
        group.bench_with_input(BenchmarkId::new("ours", n), &n, |b, _| {
            b.iter(|| symmetric_eigen(Isa::detect(), spd.clone()))
        });
    }
    group.finish();

    // CMA-ES's two products for ESN-100 (n = 200): drawing its λ = 19
    // samples (200 × 200 times 200 × 19) and the rank-μ update's first
    // panel (200 × 50 from μ = 9 products, β ≠ 0).
    let mut group = c.benchmark_group("gemm");
    group.sample_size(10);
    for &(m, n, k, beta, label) in &[
        (200usize, 19usize, 200usize, 0.0, "sample_200x19x200"),
        (200, 50, 9, 0.9, "rank_mu_200x50x9"),
    ] {
        let a = DMatrix::<f64>::from_fn(m, k, |i, j| ((i * 7 + j * 13) % 17) as f64 / 17.0);
        let b = DMatrix::<f64>::from_fn(k, n, |i, j| ((i * 5 + j * 3) % 11) as f64 / 11.0);
        let mut c = DMatrix::<f64>::from_element(m, n, 0.5);
        group.throughput(Throughput::Elements((m * n * k) as u64));
        group.bench_function(BenchmarkId::new("nalgebra", label), |bch| {
            bch.iter(|| c.gemm(1.0, &a, &b, beta))
        });
        group.bench_function(BenchmarkId::new("ours", label), |bch| {
            bch.iter(|| gemm_mat(Isa::detect(), beta, &mut c, &a, &b))
        });
    }
    group.finish();
}

/// criterion draws its report's plots with plotters, which in this
/// workspace renders text with the fonts registered at run time (the
/// `ab_glyph` feature our pictures use): without one, its first plot panics
/// with `FontUnavailable`. Register our embedded font first.
fn config() -> Criterion<CpuTime> {
    common::draw::ensure_font().expect("the embedded font");
    Criterion::default().with_measurement(CpuTime)
}

criterion_group! {
    name = benches;
    config = config();
    targets = bench
}
criterion_main!(benches);
