//! The NEAT optimiser through the ask/tell interface: exact population
//! size, speciation over generations, determinism, order independence of
//! `tell`, identical continuation after save and load, refused input.

use common::{Genome, NeatLimits, NeatNetwork};
use master::optim::neat::{distance, Neat, NeatGenome, NeatParams};
use master::optim::{Candidate, CandidateId, OptimError, Optimizer, Scored};

fn neat(preset: &str, pop: usize, seed: u64) -> Neat {
    let over: toml::Table = toml::from_str(&format!("population_size = {pop}")).unwrap();
    let params = NeatParams::from_preset(preset, Some(&over)).unwrap();
    Neat::new(params, 2, 1, seed).unwrap()
}

/// XOR error sum (0..4) of a candidate, as the minimised fitness.
fn xor_error(c: &Candidate) -> f64 {
    let Genome::Neat(desc) = &c.genome else {
        panic!("NEAT candidate without a NEAT genome")
    };
    let mut net = NeatNetwork::from_desc(desc, 2, 1, &NeatLimits::default()).unwrap();
    let mut err = 0.0;
    let mut out = [0.0f32];
    for (x, y) in [
        ([0.0, 0.0], 0.0),
        ([0.0, 1.0], 1.0),
        ([1.0, 0.0], 1.0),
        ([1.0, 1.0], 0.0),
    ] {
        net.reset();
        net.step(&x, &mut out);
        err += f64::from((out[0] - y).abs());
    }
    err
}

fn score(cands: &[Candidate]) -> Vec<Scored> {
    cands
        .iter()
        .enumerate()
        .map(|(i, c)| Scored {
            id: c.id,
            fitness: xor_error(c),
            tie_break: i as u64,
        })
        .collect()
}

fn step(n: &mut Neat) -> Vec<Candidate> {
    let cands = n.ask().unwrap();
    n.tell(&score(&cands)).unwrap();
    cands
}

#[test]
fn population_size_is_exact_every_generation() {
    for (preset, pop) in [("stanley2002", 150), ("tolman", 97), ("p2nv", 60)] {
        let mut n = neat(preset, pop, 4);
        for g in 0..25 {
            let cands = step(&mut n);
            assert_eq!(cands.len(), pop, "{preset}, generation {g}");
            let members: usize = n.species().iter().map(|s| s.members.len()).sum();
            assert_eq!(members, pop, "species partition the population");
        }
        assert_eq!(n.generation(), 25);
        assert_eq!(n.evaluations(), 25 * pop as u64);
    }
}

#[test]
fn speciation_over_generations() {
    let mut n = neat("stanley2002", 150, 9);
    let mut seen_ids = std::collections::BTreeSet::new();
    let mut max_species = 0;
    let mut persisted = 0;
    let mut prev: Vec<u32> = n.species().iter().map(|s| s.id).collect();
    for _ in 0..40 {
        step(&mut n);
        let p = n.params().clone();
        let ids: Vec<u32> = n.species().iter().map(|s| s.id).collect();
        persisted += ids.iter().filter(|i| prev.contains(i)).count();
        max_species = max_species.max(ids.len());
        for (k, s) in n.species().iter().enumerate() {
            seen_ids.insert(s.id);
            for &i in &s.members {
                let m = &n.population()[i];
                assert_eq!(m.species, s.id);
                // A genome joins the first species whose representative is
                // within the threshold: it is within its own species'
                // representative's, and outside every earlier one's. (The
                // species' founder is its own representative.)
                let d = distance(&s.representative, &m.genome, &p);
                assert!(d < n_threshold_before(&n, &p), "member within δ_t: {d}");
                for earlier in &n.species()[..k] {
                    assert!(
                        distance(&earlier.representative, &m.genome, &p)
                            >= n_threshold_before(&n, &p)
                    );
                }
            }
        }
        prev = ids;
    }
    assert!(
        max_species >= 3,
        "the population splits into species: {max_species}"
    );
    assert!(
        persisted > 40,
        "species persist across generations: {persisted}"
    );
    assert!(
        seen_ids.len() > max_species,
        "species are founded and die over time"
    );
}

/// `δ_t` as it was when the current generation was speciated (stanley2002
/// has a fixed threshold).
fn n_threshold_before(n: &Neat, p: &NeatParams) -> f64 {
    assert!(p.dynamic_threshold.is_none());
    n.threshold()
}

#[test]
fn dynamic_threshold_moves_toward_the_target_species_count() {
    // tolman: target 10 species, step 0.3, floor 0.3.
    let mut n = neat("tolman", 200, 2);
    let mut counts = Vec::new();
    // The count first overshoots (about 80 species by generation 5 from a
    // single one) and comes back down by 0.3 of δ_t per generation: judge
    // it once it has had time to settle.
    for g in 0..60 {
        let before = n.threshold();
        step(&mut n);
        let species = n.species().len();
        let expected = match species.cmp(&10) {
            std::cmp::Ordering::Less => (before - 0.3).max(0.3),
            std::cmp::Ordering::Greater => before + 0.3,
            std::cmp::Ordering::Equal => before,
        };
        assert!(
            (n.threshold() - expected).abs() < 1e-9,
            "generation {g}: {species} species, δ_t {before} -> {}",
            n.threshold()
        );
        counts.push(species);
    }
    let late = counts[40..].iter().sum::<usize>() as f64 / 20.0;
    assert!(
        (5.0..=20.0).contains(&late),
        "species count held near 10: {late}"
    );
}

#[test]
fn the_champion_of_a_species_over_five_members_is_copied_unchanged() {
    let mut n = neat("stanley2002", 150, 21);
    for _ in 0..10 {
        let cands = n.ask().unwrap();
        let scored = score(&cands);
        // The best genome of every species with more than 5 members.
        let mut champions = Vec::new();
        for s in n.species() {
            if s.members.len() > 5 {
                let best = s
                    .members
                    .iter()
                    .min_by(|&&a, &&b| {
                        scored[a]
                            .fitness
                            .partial_cmp(&scored[b].fitness)
                            .unwrap()
                            .then(a.cmp(&b))
                    })
                    .unwrap();
                champions.push(n.population()[*best].genome.clone());
            }
        }
        n.tell(&scored).unwrap();
        for champ in champions {
            assert!(
                n.population().iter().any(|m| m.genome == champ),
                "a champion was not copied"
            );
        }
    }
}

#[test]
fn same_seed_same_run_other_seed_other_run() {
    let (mut a, mut b, mut c) = (
        neat("stanley2002", 50, 1),
        neat("stanley2002", 50, 1),
        neat("stanley2002", 50, 2),
    );
    for _ in 0..10 {
        step(&mut a);
        step(&mut b);
        step(&mut c);
    }
    assert_eq!(a, b);
    assert_ne!(a.population()[0].genome, c.population()[0].genome);
}

#[test]
fn tell_order_does_not_matter() {
    let (mut a, mut b) = (neat("tolman", 80, 5), neat("tolman", 80, 5));
    for g in 0..15 {
        let ca = a.ask().unwrap();
        let cb = b.ask().unwrap();
        assert_eq!(ca, cb);
        let sa = score(&ca);
        let mut sb = sa.clone();
        // A different order every generation.
        sb.reverse();
        let k = g % sb.len();
        sb.rotate_left(k);
        a.tell(&sa).unwrap();
        b.tell(&sb).unwrap();
        assert_eq!(a, b, "generation {g}");
    }
}

#[test]
fn save_and_load_continues_identically() {
    let mut a = neat("tolman", 100, 8);
    for _ in 0..8 {
        step(&mut a);
    }
    let saved = serde_json::to_string(&a).unwrap();
    let mut b: Neat = serde_json::from_str(&saved).unwrap();
    assert_eq!(a, b);
    for _ in 0..8 {
        let ca = step(&mut a);
        let cb = step(&mut b);
        assert_eq!(ca, cb);
    }
    assert_eq!(
        serde_json::to_string(&a).unwrap(),
        serde_json::to_string(&b).unwrap()
    );
    // Saved between ask and tell, too.
    let ca = a.ask().unwrap();
    let mut c: Neat = serde_json::from_str(&serde_json::to_string(&a).unwrap()).unwrap();
    assert_eq!(c.ask(), Err(OptimError::AskPending { pending: 100 }));
    a.tell(&score(&ca)).unwrap();
    c.tell(&score(&ca)).unwrap();
    assert_eq!(a, c);
}

#[test]
fn ties_are_ranked_by_tie_break() {
    // All candidates tie: the ranking, hence the run, follows tie_break.
    let run = |reverse: bool| {
        let mut n = neat("stanley2002", 40, 3);
        let cands = n.ask().unwrap();
        let scored: Vec<Scored> = cands
            .iter()
            .enumerate()
            .map(|(i, c)| Scored {
                id: c.id,
                fitness: 1.0,
                tie_break: if reverse { 100 - i as u64 } else { i as u64 },
            })
            .collect();
        n.tell(&scored).unwrap();
        n.best().unwrap().id
    };
    assert_eq!(run(false), CandidateId(0));
    assert_eq!(run(true), CandidateId(39));
}

#[test]
fn bad_tells_are_refused_by_name() {
    let mut n = neat("stanley2002", 10, 1);
    assert_eq!(n.tell(&[]), Err(OptimError::NoPendingAsk));
    let cands = n.ask().unwrap();
    assert_eq!(n.ask(), Err(OptimError::AskPending { pending: 10 }));
    let mut s = score(&cands);
    assert_eq!(
        n.tell(&s[..9]),
        Err(OptimError::WrongCount {
            got: 9,
            expected: 10
        })
    );
    s[9].id = CandidateId(99);
    assert_eq!(
        n.tell(&s),
        Err(OptimError::UnknownCandidate(CandidateId(99)))
    );
    s[9].id = s[8].id;
    assert_eq!(n.tell(&s), Err(OptimError::DuplicateCandidate(s[8].id)));
    let mut s = score(&cands);
    s[3].fitness = f64::NAN;
    assert!(matches!(
        n.tell(&s),
        Err(OptimError::NonFiniteFitness { .. })
    ));
    s[3].fitness = -1.0;
    assert!(matches!(
        n.tell(&s),
        Err(OptimError::FitnessOutOfDomain { .. })
    ));
    // Nothing was consumed by the refusals.
    assert_eq!(n.tell(&score(&cands)), Ok(()));
    assert_eq!(n.generation(), 1);
}

fn neat_with(over: &str, seed: u64) -> Neat {
    let over: toml::Table = toml::from_str(over).unwrap();
    let params = NeatParams::from_preset("stanley2002", Some(&over)).unwrap();
    Neat::new(params, 2, 1, seed).unwrap()
}

#[test]
fn champion_copy_by_offspring_copies_a_lone_champion_with_many_offspring() {
    // Every genome its own species (tiny δ_t); genome 7 is far fitter than
    // the rest, so its one-member species gets every offspring. Children
    // are mutated clones whose weights always change (no structural
    // mutation), so an exact copy can only be the champion copy.
    for (by, copies) in [("members", 0), ("offspring", 1)] {
        let mut n = neat_with(
            &format!(
                "population_size = 20\ncompat_threshold = 0.001\nchampion_copy_by = \"{by}\"\n\
                 weight_mutate_prob = 1.0\nadd_node_prob = 0.0\nadd_link_prob = 0.0"
            ),
            5,
        );
        assert_eq!(n.species().len(), 20);
        let cands = n.ask().unwrap();
        let scored: Vec<Scored> = cands
            .iter()
            .enumerate()
            .map(|(i, c)| Scored {
                id: c.id,
                fitness: if i == 7 { 0.0 } else { 1e6 },
                tie_break: i as u64,
            })
            .collect();
        let champ = n.population()[7].genome.clone();
        n.tell(&scored).unwrap();
        let got = n.population().iter().filter(|m| m.genome == champ).count();
        assert_eq!(got, copies, "champion_copy_by = {by}");
    }
}

#[test]
fn delta_coding_fills_the_population_with_clones_of_the_two_best_champions() {
    let mut n = neat_with(
        "population_size = 30\ncompat_threshold = 0.6\n\
         population_stagnation_generations = 3\ndelta_coding = true",
        2,
    );
    // Fitness by position, the same every generation: the best (position
    // 0) never improves after generation 0, so generation 3 triggers.
    let by_position = |cands: &[Candidate]| -> Vec<Scored> {
        cands
            .iter()
            .enumerate()
            .map(|(i, c)| Scored {
                id: c.id,
                fitness: 1.0 + i as f64 / 100.0,
                tie_break: i as u64,
            })
            .collect()
    };
    for _ in 0..3 {
        let cands = n.ask().unwrap();
        n.tell(&by_position(&cands)).unwrap();
    }
    let cands = n.ask().unwrap();
    // Champions (lowest position) of the two best species.
    let mut champions: Vec<usize> = n
        .species()
        .iter()
        .map(|s| *s.members.iter().min().unwrap())
        .collect();
    champions.sort_unstable();
    assert!(champions.len() >= 2, "needs two species");
    let (a, b) = (
        n.population()[champions[0]].genome.clone(),
        n.population()[champions[1]].genome.clone(),
    );
    n.tell(&by_position(&cands)).unwrap();
    let pop = n.population();
    assert_eq!(pop.len(), 30);
    let exact = |c: &NeatGenome| pop.iter().filter(|m| m.genome == *c).count();
    assert!(exact(&a) >= 1 && exact(&b) >= 1, "one exact copy of each");
    let innovations =
        |g: &NeatGenome| -> Vec<u32> { g.conns.iter().map(|c| c.innovation).collect() };
    // A clone of `c` with its weights mutated or one link added.
    let clone_of = |g: &NeatGenome, c: &NeatGenome| {
        let (gi, ci) = (innovations(g), innovations(c));
        g.nodes == c.nodes && ci.iter().all(|i| gi.contains(i)) && gi.len() <= ci.len() + 1
    };
    let from_a = pop.iter().filter(|m| clone_of(&m.genome, &a)).count();
    assert!(
        pop.iter()
            .all(|m| clone_of(&m.genome, &a) || clone_of(&m.genome, &b)),
        "every child is a super-champion clone"
    );
    assert!(
        from_a >= 15,
        "the best species has half the population: {from_a}"
    );
}
