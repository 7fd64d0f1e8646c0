//! Criterion bench: the standard normal sampler of every result
//! (`common::normal`, the ziggurat on `libm`) against `rand_distr`'s, whose
//! algorithm and tables it copies, and one epoch's noise table (the
//! sampler's main use: 2,000 draws for `T = 200`).
//!
//! `cargo bench -p common --bench normal`

use std::hint::black_box;

use common::noise::EpochNoise;
use common::seeds::rng_from_seed;
use common::ExperimentSpec;
use criterion::{criterion_group, criterion_main, Criterion};
use rand::Rng;

fn bench_normal(c: &mut Criterion) {
    let mut group = c.benchmark_group("standard_normal_1000");
    group.bench_function("common_normal_libm", |b| {
        let mut rng = rng_from_seed(1);
        b.iter(|| {
            let mut s = 0.0;
            for _ in 0..1000 {
                s += rng.sample::<f64, _>(common::normal::StandardNormal);
            }
            black_box(s)
        })
    });
    group.bench_function("rand_distr", |b| {
        let mut rng = rng_from_seed(1);
        b.iter(|| {
            let mut s = 0.0;
            for _ in 0..1000 {
                s += rng.sample::<f64, _>(rand_distr::StandardNormal);
            }
            black_box(s)
        })
    });
    group.finish();
    let spec = ExperimentSpec::default();
    let mut seed = 0u64;
    c.bench_function("epoch_noise_table_T200", |b| {
        b.iter(|| {
            seed += 1;
            black_box(EpochNoise::new(&spec, seed))
        })
    });
}

/// criterion draws its plots with plotters, which needs a font registered
/// at run time once `common`'s `draw` feature is on (it turns on plotters'
/// `ab_glyph`, as in `cargo bench --workspace`); without one the first plot
/// panics with `FontUnavailable`.
fn config() -> Criterion {
    #[cfg(feature = "draw")]
    common::draw::ensure_font().expect("the embedded font");
    Criterion::default()
}

criterion_group! {
    name = benches;
    config = config();
    targets = bench_normal
}
criterion_main!(benches);
