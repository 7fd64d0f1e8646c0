//! Criterion benches of the controllers (one epoch per controller once the
//! epoch runner exists).

use criterion::{black_box, criterion_group, criterion_main, Criterion};

fn bench_tanh(c: &mut Criterion) {
    let mut xs: Vec<f32> = (0..100).map(|i| (i as f32 - 50.0) * 0.1).collect();
    c.bench_function("tanh_100", |b| {
        b.iter(|| {
            common::controller::tanh::tanh_in_place(black_box(&mut xs));
        })
    });
}

criterion_group!(benches, bench_tanh);
criterion_main!(benches);
