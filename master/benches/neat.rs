//! One NEAT reproduction step (speciate, select, breed: everything `tell`
//! does) at population 500, preset `tolman`, 8 inputs and 2 outputs as in
//! the maze.
//!
//! The population is first evolved for 150 generations on a synthetic
//! fitness that rewards structure (hidden nodes and enabled links) with a
//! pseudo-random part, so that the genomes have a realistic, grown size;
//! the figure printed before the measurement gives their mean size.

use criterion::{criterion_group, criterion_main, BatchSize, Criterion};
use master::optim::neat::{Neat, NeatParams};
use master::optim::{Optimizer, Scored};

/// Deterministic pseudo-random fitness favouring larger genomes.
fn synthetic(neat: &mut Neat) -> Vec<Scored> {
    let cands = neat.ask().expect("ask");
    cands
        .iter()
        .enumerate()
        .map(|(i, c)| {
            let g = neat.genome(c.id).expect("current candidate");
            let size = (g.hidden_nodes() * 3 + g.enabled_links()) as f64;
            let noise =
                (c.id.0.wrapping_mul(0x9E37_79B9_7F4A_7C15) >> 40) as f64 / (1u64 << 24) as f64;
            Scored {
                id: c.id,
                fitness: 100.0 / (1.0 + size) + 5.0 * noise,
                tie_break: i as u64,
            }
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let params = NeatParams::from_preset("tolman", None).expect("preset");
    let mut neat = Neat::new(params, 8, 2, 1).expect("neat");
    for _ in 0..150 {
        let s = synthetic(&mut neat);
        neat.tell(&s).expect("tell");
    }
    let scored = synthetic(&mut neat);
    let pop = neat.population();
    let genes: usize = pop.iter().map(|m| m.genome.conns.len()).sum();
    let hidden: usize = pop.iter().map(|m| m.genome.hidden_nodes()).sum();
    println!(
        "population {}: mean {:.1} connection genes, {:.1} hidden nodes, {} species",
        pop.len(),
        genes as f64 / pop.len() as f64,
        hidden as f64 / pop.len() as f64,
        neat.species().len()
    );
    c.bench_function("neat_reproduce_pop500", |b| {
        b.iter_batched(
            || neat.clone(),
            |mut n| {
                n.tell(&scored).expect("tell");
                n
            },
            BatchSize::LargeInput,
        )
    });
}

/// See `benches/cma.rs`: criterion's plots need a registered font here.
fn config() -> Criterion {
    common::draw::ensure_font().expect("the embedded font");
    Criterion::default()
}

criterion_group! {
    name = benches;
    config = config();
    targets = bench
}
criterion_main!(benches);
