//! NEAT genome operators on hand-made genomes: innovation numbering,
//! crossover alignment, the compatibility distance, export.

use common::{NeatLimits, NeatNetwork, NeatNodeKind};
use master::optim::neat::{
    add_link, add_node, crossover, distance, ConnGene, DisabledGeneRule, InnovationRegistry,
    NeatGenome, NeatParams, NodeGene, OldGeneWalk,
};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn params() -> NeatParams {
    NeatParams::from_preset("stanley2002", None).unwrap()
}

fn conn(innovation: u32, from: u32, to: u32, weight: f64, enabled: bool) -> ConnGene {
    ConnGene {
        innovation,
        from,
        to,
        weight,
        enabled,
    }
}

/// Nodes 0, 1 inputs, 2 bias, 3 output, then hidden `4..`.
fn genome(hidden: &[u32], conns: Vec<ConnGene>) -> NeatGenome {
    let mut nodes = vec![
        NodeGene {
            id: 0,
            kind: NeatNodeKind::Input,
        },
        NodeGene {
            id: 1,
            kind: NeatNodeKind::Input,
        },
        NodeGene {
            id: 2,
            kind: NeatNodeKind::Bias,
        },
        NodeGene {
            id: 3,
            kind: NeatNodeKind::Output,
        },
    ];
    nodes.extend(hidden.iter().map(|&id| NodeGene {
        id,
        kind: NeatNodeKind::Hidden,
    }));
    NeatGenome { nodes, conns }
}

#[test]
fn registry_gives_the_same_numbers_to_the_same_mutation_within_a_generation() {
    let mut reg = InnovationRegistry::new(10, 5);
    let a = reg.link(0, 3);
    assert_eq!(a, 10);
    assert_eq!(reg.link(0, 3), a, "same link, same generation");
    assert_eq!(reg.link(1, 3), 11, "a different link gets the next number");
    let s = reg.split(4);
    assert_eq!(s, (5, 12, 13), "split: new node, in-link, out-link");
    assert_eq!(reg.split(4), s, "same split, same generation");
    assert_eq!(reg.split(7), (6, 14, 15));
    reg.new_generation();
    assert_eq!(reg.link(0, 3), 16, "a new generation forgets mutations");
    assert_eq!(reg.split(4), (7, 17, 18), "counters are never reset");
}

#[test]
fn two_genomes_splitting_the_same_link_get_the_same_node_and_innovations() {
    // Initial 1-input genomes: links input->out (innovation 0) and
    // bias->out (1). Only the first may be split (bias links are not), so
    // both clones split innovation 0.
    let mut p = params();
    p.split_old_genes_below = 0;
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let base = NeatGenome::initial(1, 1, 1.0, &mut rng);
    let (innov, node) = NeatGenome::initial_counters(1, 1);
    assert_eq!((innov, node), (2, 3));
    let mut reg = InnovationRegistry::new(innov, node);
    let (mut a, mut b) = (base.clone(), base.clone());
    assert!(add_node(&mut a, &mut reg, &p, &mut rng));
    assert!(add_node(&mut b, &mut reg, &p, &mut rng));
    let innovations = |g: &NeatGenome| g.conns.iter().map(|c| c.innovation).collect::<Vec<_>>();
    assert_eq!(innovations(&a), vec![0, 1, 2, 3]);
    assert_eq!(a.nodes, b.nodes);
    assert_eq!(innovations(&a), innovations(&b));
    assert!(!a.conns[0].enabled, "the split link is disabled");
    assert_eq!(a.conns[2].weight, 1.0, "the in-link gets weight 1");
    assert_eq!(
        a.conns[3].weight, base.conns[0].weight,
        "the out-link the old weight"
    );
    assert_eq!(a.hidden_nodes(), 1);
}

/// Which gene an add-node mutation split, as frequencies over `trials`
/// seeds: `counts[k]` for gene `k`, and the failures.
fn split_frequencies(g0: &NeatGenome, p: &NeatParams, trials: u64) -> (Vec<f64>, f64) {
    let mut counts = vec![0u64; g0.conns.len()];
    let mut failures = 0u64;
    for seed in 0..trials {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut reg = InnovationRegistry::new(100, 100);
        let mut g = g0.clone();
        if add_node(&mut g, &mut reg, p, &mut rng) {
            let k = (0..g0.conns.len())
                .find(|&k| g0.conns[k].enabled && !g.conns[k].enabled)
                .expect("the split gene is disabled");
            counts[k] += 1;
        } else {
            assert_eq!(g, *g0, "a failed add-node leaves the genome alone");
            failures += 1;
        }
    }
    let f = |c: u64| c as f64 / trials as f64;
    (counts.into_iter().map(f).collect(), f(failures))
}

#[test]
fn the_old_gene_walk_of_add_node_follows_its_rule() {
    // Genes: 0 in0->out (enabled), 1 in1->out (disabled), 2 bias->out,
    // 3 in0->h4, 4 h4->out: 5 genes, under split_old_genes_below = 15.
    let g0 = genome(
        &[4],
        vec![
            conn(0, 0, 3, 0.5, true),
            conn(1, 1, 3, 0.5, false),
            conn(2, 2, 3, 0.5, true),
            conn(3, 0, 4, 1.0, true),
            conn(4, 4, 3, 0.5, true),
        ],
    );
    let mut p = params();
    assert_eq!(p.split_old_genes_below, 15);
    let trials = 20_000;
    let close = |got: f64, want: f64| (got - want).abs() < 0.015;

    // Eligible genes only (0, 3, 4), each taken with 0.7.
    p.split_old_genes_walk = OldGeneWalk::Eligible;
    let (c, fail) = split_frequencies(&g0, &p, trials);
    for (got, want) in [(c[0], 0.7), (c[3], 0.21), (c[4], 0.063), (fail, 0.027)] {
        assert!(close(got, want), "eligible walk: {got} vs {want}");
    }
    assert_eq!((c[1], c[2]), (0.0, 0.0));

    // NEAT's walk: stopping on the disabled gene 1 fails (0.3 x 0.7), the
    // bias gene 2 is passed over, then genes 3 and 4.
    p.split_old_genes_walk = OldGeneWalk::AllGenes;
    let (c, fail) = split_frequencies(&g0, &p, trials);
    let want_fail = 0.3 * 0.7 + 0.3f64.powi(4);
    for (got, want) in [
        (c[0], 0.7),
        (c[3], 0.3 * 0.3 * 0.7),
        (c[4], 0.3f64.powi(3) * 0.7),
        (fail, want_fail),
    ] {
        assert!(close(got, want), "NEAT walk: {got} vs {want}");
    }
    assert_eq!((c[1], c[2]), (0.0, 0.0));
}

#[test]
fn add_link_numbers_the_same_link_alike_and_refuses_recurrent_ones_when_told() {
    let mut p = params();
    p.recurrent_link_prob = 0.0;
    p.add_link_tries = 200;
    // in0 -> h4 -> out3 and in1 -> out3: possible new feed-forward links
    // are in0->out3, in1->h4, bias->h4, bias->out3.
    let g0 = genome(
        &[4],
        vec![
            conn(0, 0, 4, 1.0, true),
            conn(1, 4, 3, 1.0, true),
            conn(2, 1, 3, 1.0, true),
        ],
    );
    let mut reg = InnovationRegistry::new(3, 5);
    let mut numbers = std::collections::BTreeMap::new();
    for seed in 0..40 {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut g = g0.clone();
        assert!(add_link(&mut g, &mut reg, &p, &mut rng));
        let new = *g.conns.iter().find(|c| c.innovation >= 3).unwrap();
        assert!(
            !g.has_cycle(),
            "no recurrent link when recurrent_link_prob = 0"
        );
        let prev = numbers.insert((new.from, new.to), new.innovation);
        assert!(prev.is_none() || prev == Some(new.innovation));
    }
    assert!(numbers.len() >= 2, "several different links were added");

    p.recurrent_link_prob = 1.0;
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut g = g0.clone();
    assert!(add_link(&mut g, &mut reg, &p, &mut rng));
    assert!(g.has_cycle(), "a recurrent link closes a cycle");
}

#[test]
fn crossover_aligns_by_innovation_and_takes_disjoint_and_excess_from_the_fitter() {
    let mut p = params();
    p.disabled_gene_rule = DisabledGeneRule::Paper;
    // fitter: 0 1 2 4 6      other: 0 1 3 5 7 8
    let fitter = genome(
        &[4, 5],
        vec![
            conn(0, 0, 3, 1.0, true),
            conn(1, 1, 3, 1.0, true),
            conn(2, 2, 3, 1.0, true),
            conn(4, 0, 4, 1.0, true),
            conn(6, 4, 3, 1.0, true),
        ],
    );
    let other = genome(
        &[5, 6],
        vec![
            conn(0, 0, 3, 3.0, true),
            conn(1, 1, 3, 3.0, true),
            conn(3, 1, 5, 3.0, true),
            conn(5, 5, 3, 3.0, true),
            conn(7, 0, 6, 3.0, true),
            conn(8, 6, 3, 3.0, true),
        ],
    );
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut from_other = 0;
    for _ in 0..50 {
        let child = crossover(&fitter, &other, false, &p, &mut rng);
        let innovs: Vec<u32> = child.conns.iter().map(|c| c.innovation).collect();
        assert_eq!(
            innovs,
            vec![0, 1, 2, 4, 6],
            "the fitter parent's genes only"
        );
        for c in &child.conns[..2] {
            assert!(
                c.weight == 1.0 || c.weight == 3.0,
                "matching: either parent"
            );
            from_other += usize::from(c.weight == 3.0);
        }
        assert!(child.conns[2..].iter().all(|c| c.weight == 1.0));
        let ids: Vec<u32> = child.nodes.iter().map(|n| n.id).collect();
        assert_eq!(ids, vec![0, 1, 2, 3, 4], "the nodes its links use");
    }
    assert!(
        (30..=70).contains(&from_other),
        "matching genes come from either parent about half of the time: {from_other}/100"
    );
    let avg = crossover(&fitter, &other, true, &p, &mut rng);
    assert_eq!(avg.conns[0].weight, 2.0, "averaging takes the mean weight");
    assert_eq!(avg.conns[1].weight, 2.0);
}

#[test]
fn crossover_disables_a_gene_disabled_in_either_parent_with_the_stated_probability() {
    let mut p = params();
    let a = genome(
        &[],
        vec![conn(0, 0, 3, 1.0, true), conn(1, 1, 3, 1.0, false)],
    );
    let b = genome(
        &[],
        vec![conn(0, 0, 3, 1.0, false), conn(1, 1, 3, 1.0, true)],
    );
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    p.disabled_gene_prob = 1.0;
    let c = crossover(&a, &b, false, &p, &mut rng);
    assert!(!c.conns[0].enabled && !c.conns[1].enabled);
    p.disabled_gene_prob = 0.0;
    let c = crossover(&a, &b, false, &p, &mut rng);
    assert!(c.conns[0].enabled && c.conns[1].enabled);
    p.disabled_gene_prob = 0.75;
    let disabled: usize = (0..2000)
        .map(|_| usize::from(!crossover(&a, &b, true, &p, &mut rng).conns[0].enabled))
        .sum();
    assert!(
        (1400..=1600).contains(&disabled),
        "75% of 2000 inherited genes disabled: {disabled}"
    );
}

#[test]
fn crossover_skips_a_second_gene_for_the_same_link() {
    // The same link 0 -> 3 invented twice, with innovations 0 and 9.
    let p = params();
    let a = genome(
        &[],
        vec![conn(0, 0, 3, 1.0, true), conn(9, 0, 3, 2.0, true)],
    );
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let c = crossover(&a, &a, false, &p, &mut rng);
    assert_eq!(c.conns.len(), 1);
    NeatNetwork::from_desc(&c.to_desc(), 2, 1, &NeatLimits::default()).unwrap();
}

#[test]
fn distance_on_hand_made_genomes() {
    let p = params(); // c1 = c2 = 1, c3 = 0.4
    let a = genome(
        &[4],
        vec![
            conn(0, 0, 3, 1.0, true),
            conn(1, 1, 3, -1.0, true),
            conn(2, 2, 3, 0.5, false),
            conn(4, 0, 4, 2.0, true),
        ],
    );
    let b = genome(
        &[5],
        vec![
            conn(0, 0, 3, 2.0, true),
            conn(1, 1, 3, 1.0, true),
            conn(3, 1, 5, 0.0, true),
            conn(5, 5, 3, 0.0, true),
            conn(6, 2, 5, 0.0, true),
        ],
    );
    // Matching 0 and 1: |1-2| + |-1-1| = 3, mean 1.5. Disjoint: 2 (a), 3,
    // 4 (a) = 3. Excess: 5, 6 = 2. N = 1 (fewer than 20 genes).
    let expected = 2.0 + 3.0 + 0.4 * 1.5;
    assert!((distance(&a, &b, &p) - expected).abs() < 1e-12);
    assert!((distance(&b, &a, &p) - expected).abs() < 1e-12, "symmetric");
    assert_eq!(distance(&a, &a, &p), 0.0);

    // With 20 genes or more, N is the larger genome's gene count.
    let big: Vec<ConnGene> = (0..20).map(|i| conn(i, 0, 3, 0.0, true)).collect();
    let small: Vec<ConnGene> = (0..10).map(|i| conn(i, 0, 3, 1.0, true)).collect();
    let (g20, g10) = (genome(&[], big), genome(&[], small));
    let expected = 10.0 / 20.0 + 0.4 * 1.0;
    assert!((distance(&g20, &g10, &p) - expected).abs() < 1e-12);

    // No matching gene: the weight term is 0.
    let x = genome(&[], vec![conn(0, 0, 3, 5.0, true)]);
    let y = genome(&[], vec![conn(1, 1, 3, -5.0, true)]);
    assert_eq!(distance(&x, &y, &p), 2.0);
}

#[test]
fn export_to_the_phenotype_and_to_json() {
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let g = NeatGenome::initial(8, 2, 1.0, &mut rng);
    assert_eq!(
        g.conns.len(),
        18,
        "8 inputs + bias fully connected to 2 outputs"
    );
    let desc = g.to_desc();
    let mut net = NeatNetwork::from_desc(&desc, 8, 2, &NeatLimits::default()).unwrap();
    let mut out = [0.0f32; 2];
    net.step(&[0.5; 8], &mut out);
    assert!(out.iter().all(|o| (0.0..=1.0).contains(o)));
    let back: NeatGenome = serde_json::from_str(&g.to_json()).unwrap();
    assert_eq!(back, g);
    assert_eq!(desc.links.len(), 18);
    assert_eq!(desc.links[3].weight, g.conns[3].weight);
}
