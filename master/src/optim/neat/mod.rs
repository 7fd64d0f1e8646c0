//! NEAT (Stanley and Miikkulainen 2002, "Evolving Neural Networks through
//! Augmenting Topologies", Evolutionary Computation 10(2)) behind the
//! ask/tell [`Optimizer`] interface, with recurrent links.
//!
//! - **Genome** ([`NeatGenome`]): node genes and connection genes with
//!   innovation numbers; an [`InnovationRegistry`] gives the same numbers to
//!   the same structural mutation within one generation.
//! - **Speciation**: `δ = c1·E/N + c2·D/N + c3·W̄` ([`distance`]), with the
//!   paper's convention: `N = 1` while both genomes have fewer than 20
//!   connection genes (`normalise_min_genes`), otherwise `N` is the larger
//!   genome's connection-gene count. Each genome joins the first species
//!   (in ascending species id) whose representative, a member of the previous
//!   generation (random by default), is closer than `δ_t`; otherwise it
//!   founds a species. Optionally `δ_t` moves toward a target species count.
//! - **Selection**: explicit fitness sharing (a member's fitness divided by
//!   its species' size); offspring allotted in proportion to each species'
//!   summed adjusted fitness, rounded by largest remainder so that the
//!   population size is exact; only the best `floor(r·size) + 1` members of a
//!   species (`r = survival_threshold`) become parents; a species' champion
//!   is copied unchanged when the species has more than 5 members; a species
//!   whose best fitness has not improved for 15 generations gets no
//!   offspring unless it holds the population's best genome. NEAT 1.2 C++
//!   variants are parameters: the champion copy decided by offspring count,
//!   a stagnation penalty factor (0.01) without sparing the best species,
//!   and population stagnation with "delta coding" (the two best species'
//!   champions cloned into the whole population).
//! - **Fitness**: the optimiser is told the minimised `F` (possibly
//!   Vickrey-thresholded, `F > -1`) and maximises `f = 1/(1+F)`. Among equal
//!   `f`, the lower [`Scored::tie_break`] ranks first (then the lower id).
//! - **Determinism**: everything is drawn from one `ChaCha8Rng` seeded at
//!   construction, and results are indexed by candidate id, so a run depends
//!   only on the seed and the fitness values, not on the order of `tell`.
//!   The whole state is serde: saving and loading continues identically.
//!
//! ```
//! use master::optim::{Optimizer, Scored};
//! use master::optim::neat::{Neat, NeatParams};
//! let over: toml::Table = toml::from_str("population_size = 20").unwrap();
//! let params = NeatParams::from_preset("stanley2002", Some(&over)).unwrap();
//! let mut neat = Neat::new(params, 2, 1, 7).unwrap();
//! let cands = neat.ask().unwrap();
//! let scored: Vec<Scored> = cands
//!     .iter()
//!     .enumerate()
//!     .map(|(i, c)| Scored { id: c.id, fitness: i as f64, tie_break: i as u64 })
//!     .collect();
//! neat.tell(&scored).unwrap();
//! assert_eq!(neat.ask().unwrap().len(), 20);
//! ```

mod genome;
mod params;

pub use genome::{
    add_link, add_node, crossover, distance, mutate, mutate_weights, ConnGene, InnovationRegistry,
    NeatGenome, NodeGene,
};
pub use params::{
    ChampionCopyBy, DisabledGeneRule, DynamicThreshold, NeatParams, OldGeneWalk, Representative,
    WeightMutation, PRESETS,
};

use std::cmp::Ordering;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::{Candidate, CandidateId, OptimError, Optimizer, Scored, StopReason};

/// A member of the current generation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Member {
    pub id: CandidateId,
    pub genome: NeatGenome,
    /// Id of the member's species.
    pub species: u32,
}

/// A species.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Species {
    pub id: u32,
    /// The genome new genomes are compared with.
    pub representative: NeatGenome,
    /// Indices into the population.
    pub members: Vec<usize>,
    /// Best maximised fitness `1/(1+F)` the species has ever had (-1 before
    /// its first evaluation).
    pub best_fitness: f64,
    /// Generation in which `best_fitness` last improved (or the species was
    /// founded).
    pub last_improved: u64,
}

/// What one generation looked like (after its `tell`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GenerationStats {
    /// The generation the figures are about (0 = initial population).
    pub generation: u64,
    /// Lowest told (raw, minimised) fitness `F` of the generation.
    pub best_raw_fitness: f64,
    /// Species among that generation's members.
    pub species: usize,
    /// `δ_t` that speciates the next generation.
    pub threshold: f64,
    /// Hidden nodes of the generation's best genome.
    pub best_hidden_nodes: usize,
}

/// The best genome seen so far (lowest told `F`, first seen on ties).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BestSoFar {
    pub id: CandidateId,
    pub genome: NeatGenome,
    pub raw_fitness: f64,
    pub generation: u64,
}

/// The NEAT optimiser: the whole state, serde.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Neat {
    params: NeatParams,
    n_inputs: usize,
    n_outputs: usize,
    rng: ChaCha8Rng,
    registry: InnovationRegistry,
    population: Vec<Member>,
    species: Vec<Species>,
    threshold: f64,
    next_species: u32,
    next_candidate: u64,
    generation: u64,
    evaluations: u64,
    asked: bool,
    population_best: f64,
    population_last_improved: u64,
    best: Option<BestSoFar>,
    last_stats: Option<GenerationStats>,
}

/// Probability that a super-champion clone has its weights mutated rather
/// than a link added (NEAT 1.2 C++, `Species::reproduce`).
const SUPER_CHAMPION_WEIGHT_PROB: f64 = 0.8;

/// Below every maximised fitness `1/(1+F)` (always > 0); finite, so that
/// the state survives JSON.
const NO_FITNESS: f64 = -1.0;

/// One told result, in the optimiser's terms.
#[derive(Debug, Clone, Copy)]
struct Fit {
    /// `1/(1+F)`, maximised.
    f: f64,
    tie: u64,
    id: u64,
}

/// Ranking: higher `f` first, then lower tie-break, then lower id.
fn rank(a: &Fit, b: &Fit) -> Ordering {
    b.f.partial_cmp(&a.f)
        .unwrap_or(Ordering::Equal)
        .then(a.tie.cmp(&b.tie))
        .then(a.id.cmp(&b.id))
}

impl Neat {
    /// A NEAT run on networks with `n_inputs` inputs (plus a bias) and
    /// `n_outputs` outputs: the initial population is fully connected with
    /// weights uniform in `±initial_weight_power`, and speciated.
    pub fn new(
        params: NeatParams,
        n_inputs: usize,
        n_outputs: usize,
        seed: u64,
    ) -> Result<Self, OptimError> {
        params.validate()?;
        if n_outputs == 0 {
            return Err(OptimError::InvalidOption {
                field: "n_outputs".into(),
                message: "a NEAT network needs at least one output".into(),
            });
        }
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (innov, node) = NeatGenome::initial_counters(n_inputs, n_outputs);
        let population: Vec<Member> = (0..params.population_size)
            .map(|i| Member {
                id: CandidateId(i as u64),
                genome: NeatGenome::initial(
                    n_inputs,
                    n_outputs,
                    params.initial_weight_power,
                    &mut rng,
                ),
                species: 0,
            })
            .collect();
        let mut neat = Self {
            threshold: params.compat_threshold,
            n_inputs,
            n_outputs,
            rng,
            registry: InnovationRegistry::new(innov, node),
            next_candidate: population.len() as u64,
            population,
            species: Vec::new(),
            next_species: 0,
            generation: 0,
            evaluations: 0,
            asked: false,
            population_best: NO_FITNESS,
            population_last_improved: 0,
            best: None,
            last_stats: None,
            params,
        };
        neat.speciate();
        Ok(neat)
    }

    /// The parameters in use.
    pub fn params(&self) -> &NeatParams {
        &self.params
    }

    /// The current generation's members.
    pub fn population(&self) -> &[Member] {
        &self.population
    }

    /// The current species.
    pub fn species(&self) -> &[Species] {
        &self.species
    }

    /// The current compatibility threshold `δ_t`.
    pub fn threshold(&self) -> f64 {
        self.threshold
    }

    /// The genome of a current candidate.
    pub fn genome(&self, id: CandidateId) -> Option<&NeatGenome> {
        self.index_of(id).map(|i| &self.population[i].genome)
    }

    /// The best genome told so far.
    pub fn best(&self) -> Option<&BestSoFar> {
        self.best.as_ref()
    }

    /// Figures of the last completed generation.
    pub fn last_stats(&self) -> Option<&GenerationStats> {
        self.last_stats.as_ref()
    }

    /// Network inputs (without the bias) and outputs.
    pub fn io(&self) -> (usize, usize) {
        (self.n_inputs, self.n_outputs)
    }

    fn index_of(&self, id: CandidateId) -> Option<usize> {
        let base = self.population.first()?.id.0;
        let i = usize::try_from(id.0.checked_sub(base)?).ok()?;
        (self.population.get(i)?.id == id).then_some(i)
    }

    /// Assign every member to a species (representatives are those of the
    /// previous generation, already set), drop empty species, then move
    /// `δ_t` if dynamic.
    fn speciate(&mut self) {
        for s in &mut self.species {
            s.members.clear();
        }
        for i in 0..self.population.len() {
            let g = &self.population[i].genome;
            let found = self
                .species
                .iter()
                .position(|s| distance(&s.representative, g, &self.params) < self.threshold);
            let k = match found {
                Some(k) => k,
                None => {
                    self.species.push(Species {
                        id: self.next_species,
                        representative: g.clone(),
                        members: Vec::new(),
                        best_fitness: NO_FITNESS,
                        last_improved: self.generation,
                    });
                    self.next_species += 1;
                    self.species.len() - 1
                }
            };
            self.species[k].members.push(i);
            self.population[i].species = self.species[k].id;
        }
        self.species.retain(|s| !s.members.is_empty());
        if let Some(d) = self.params.dynamic_threshold {
            match self.species.len().cmp(&d.target_species) {
                Ordering::Less => self.threshold = (self.threshold - d.step).max(d.min_threshold),
                Ordering::Greater => self.threshold += d.step,
                Ordering::Equal => {}
            }
        }
    }

    /// Offspring per species: proportional to the mean member fitness (the
    /// sum of shared fitness) times the species' `factor`, largest
    /// remainder. Species with a zero factor get none; if every product is
    /// zero, the species with a positive factor share the population
    /// equally.
    fn allot(&self, fits: &[Fit], factor: &[f64]) -> Vec<usize> {
        let pop = self.params.population_size;
        let means: Vec<f64> = self
            .species
            .iter()
            .zip(factor)
            .map(|(s, &w)| {
                if w > 0.0 {
                    w * s.members.iter().map(|&i| fits[i].f).sum::<f64>() / s.members.len() as f64
                } else {
                    0.0
                }
            })
            .collect();
        let total: f64 = means.iter().sum();
        let eligible: Vec<bool> = factor.iter().map(|&w| w > 0.0).collect();
        let n_eligible = eligible.iter().filter(|&&e| e).count().max(1);
        let exact: Vec<f64> = means
            .iter()
            .zip(&eligible)
            .map(|(&m, &e)| {
                if total > 0.0 && total.is_finite() {
                    pop as f64 * m / total
                } else if e {
                    pop as f64 / n_eligible as f64
                } else {
                    0.0
                }
            })
            .collect();
        let mut counts: Vec<usize> = exact.iter().map(|x| x.floor() as usize).collect();
        let assigned: usize = counts.iter().sum();
        let mut order: Vec<usize> = (0..counts.len()).filter(|&k| eligible[k]).collect();
        order.sort_by(|&a, &b| {
            let (ra, rb) = (exact[a] - exact[a].floor(), exact[b] - exact[b].floor());
            rb.partial_cmp(&ra)
                .unwrap_or(Ordering::Equal)
                .then(a.cmp(&b))
        });
        for k in order.iter().cycle().take(pop.saturating_sub(assigned)) {
            counts[*k] += 1;
        }
        counts
    }

    /// Offspring per species for generation `g` (members sorted by rank,
    /// `best_k` the species of the population's best genome), and how many
    /// of them are super-champion clones. Stagnant species have their
    /// fitness multiplied by `stagnation_penalty` (the best one spared if
    /// `stagnation_spares_best`); if that leaves no species with a positive
    /// factor, the best species gets the whole population (as NEAT 1.2 C++
    /// when the population "died"). After population stagnation only the
    /// two best species reproduce (delta coding: half the population each,
    /// as super-champion clones).
    fn plan(&mut self, fits: &[Fit], best_k: usize) -> (Vec<usize>, Vec<usize>) {
        let g = self.generation;
        let mut factor: Vec<f64> = self
            .species
            .iter()
            .enumerate()
            .map(|(k, s)| {
                if (k == best_k && self.params.stagnation_spares_best)
                    || g - s.last_improved < self.params.stagnation_generations
                {
                    1.0
                } else {
                    self.params.stagnation_penalty
                }
            })
            .collect();
        if factor.iter().all(|&w| w <= 0.0) {
            factor[best_k] = 1.0;
        }
        // Offspring per species, and how many of them are super-champion
        // clones (delta coding).
        let mut super_clones = vec![0usize; self.species.len()];
        let mut counts = None;
        if let Some(limit) = self.params.population_stagnation_generations {
            if g - self.population_last_improved >= limit {
                let mut by_top: Vec<usize> = (0..self.species.len()).collect();
                by_top.sort_by(|&a, &b| {
                    rank(
                        &fits[self.species[a].members[0]],
                        &fits[self.species[b].members[0]],
                    )
                });
                if self.params.delta_coding {
                    let pop = self.params.population_size;
                    let mut c = vec![0usize; self.species.len()];
                    if by_top.len() == 1 {
                        c[by_top[0]] = pop;
                    } else {
                        c[by_top[0]] = pop / 2;
                        c[by_top[1]] = pop - pop / 2;
                    }
                    for &k in by_top.iter().take(2) {
                        self.species[k].last_improved = g;
                    }
                    super_clones.clone_from(&c);
                    counts = Some(c);
                } else {
                    factor = vec![0.0; self.species.len()];
                    for &k in by_top.iter().take(2) {
                        factor[k] = 1.0;
                    }
                }
                self.population_last_improved = g;
            }
        }
        let counts = counts.unwrap_or_else(|| self.allot(fits, &factor));
        (counts, super_clones)
    }

    /// Breed the next generation from the told fitness and speciate it.
    fn reproduce(&mut self, fits: &[Fit]) {
        let g = self.generation;
        let p = self.params.clone();
        for s in &mut self.species {
            s.members.sort_by(|&a, &b| rank(&fits[a], &fits[b]));
        }
        // Champion of the population and species bookkeeping.
        let mut best_k = 0;
        for s in &mut self.species {
            let top = fits[s.members[0]].f;
            if top > s.best_fitness {
                s.best_fitness = top;
                s.last_improved = g;
            }
        }
        for k in 1..self.species.len() {
            let (a, b) = (self.species[k].members[0], self.species[best_k].members[0]);
            if rank(&fits[a], &fits[b]) == Ordering::Less {
                best_k = k;
            }
        }
        let pop_top = fits[self.species[best_k].members[0]].f;
        if pop_top > self.population_best {
            self.population_best = pop_top;
            self.population_last_improved = g;
        }
        let (counts, super_clones) = self.plan(fits, best_k);

        self.registry.new_generation();
        let mut next: Vec<NeatGenome> = Vec::with_capacity(p.population_size);
        for (k, &n) in counts.iter().enumerate() {
            if n == 0 {
                continue;
            }
            let members = &self.species[k].members;
            let size = members.len();
            let pool_len = ((p.survival_threshold * size as f64).floor() as usize + 1).min(size);
            let pool = &members[..pool_len];
            let mut made = 0;
            let champion = &self.population[members[0]].genome;
            // Super-champion clones: weights mutated (or a link added), the
            // last one exact.
            for j in 0..super_clones[k] {
                let mut child = champion.clone();
                if j + 1 < super_clones[k] {
                    if p.add_link_prob == 0.0 || self.rng.random_bool(SUPER_CHAMPION_WEIGHT_PROB) {
                        mutate_weights(&mut child, &p, &mut self.rng);
                    } else {
                        add_link(&mut child, &mut self.registry, &p, &mut self.rng);
                    }
                }
                next.push(child);
                made += 1;
            }
            let copy_size = match p.champion_copy_by {
                ChampionCopyBy::Members => size,
                ChampionCopyBy::Offspring => n,
            };
            if made == 0 && copy_size > p.champion_copy_above {
                next.push(champion.clone());
                made += 1;
            }
            while made < n {
                let child = if pool.len() == 1 || self.rng.random_bool(p.mutate_only_prob) {
                    let parent = pool[self.rng.random_range(0..pool.len())];
                    let mut child = self.population[parent].genome.clone();
                    mutate(&mut child, &mut self.registry, &p, &mut self.rng);
                    child
                } else {
                    let mom = pool[self.rng.random_range(0..pool.len())];
                    let dad = if self.species.len() > 1
                        && self.rng.random_bool(p.interspecies_mate_prob)
                    {
                        let mut other = self.rng.random_range(0..self.species.len() - 1);
                        if other >= k {
                            other += 1;
                        }
                        self.species[other].members[0]
                    } else {
                        pool[self.rng.random_range(0..pool.len())]
                    };
                    let (fitter, weaker) = if rank(&fits[mom], &fits[dad]) == Ordering::Greater {
                        (dad, mom)
                    } else {
                        (mom, dad)
                    };
                    let average = self.rng.random_bool(p.mate_multipoint_avg_prob);
                    let (gf, gw) = (
                        &self.population[fitter].genome,
                        &self.population[weaker].genome,
                    );
                    let mut child = crossover(gf, gw, average, &p, &mut self.rng);
                    let mutate_too = !self.rng.random_bool(p.mate_only_prob)
                        || mom == dad
                        || distance(gf, gw, &p) == 0.0;
                    if mutate_too {
                        mutate(&mut child, &mut self.registry, &p, &mut self.rng);
                    }
                    child
                };
                next.push(child);
                made += 1;
            }
        }
        // Representatives from this (the previous) generation.
        for k in 0..self.species.len() {
            let members = &self.species[k].members;
            let pick = match p.representative {
                Representative::Random => members[self.rng.random_range(0..members.len())],
                Representative::Champion => members[0],
            };
            self.species[k].representative = self.population[pick].genome.clone();
        }
        let base = self.next_candidate;
        self.next_candidate += next.len() as u64;
        self.population = next
            .into_iter()
            .enumerate()
            .map(|(i, genome)| Member {
                id: CandidateId(base + i as u64),
                genome,
                species: 0,
            })
            .collect();
        self.generation += 1;
        self.speciate();
    }
}

impl Optimizer for Neat {
    fn ask(&mut self) -> Result<Vec<Candidate>, OptimError> {
        if self.asked {
            return Err(OptimError::AskPending {
                pending: self.population.len(),
            });
        }
        self.asked = true;
        Ok(self
            .population
            .iter()
            .map(|m| Candidate {
                id: m.id,
                genome: common::Genome::Neat(m.genome.to_desc()),
            })
            .collect())
    }

    fn tell(&mut self, scored: &[Scored]) -> Result<(), OptimError> {
        if !self.asked {
            return Err(OptimError::NoPendingAsk);
        }
        if scored.len() != self.population.len() {
            return Err(OptimError::WrongCount {
                got: scored.len(),
                expected: self.population.len(),
            });
        }
        let mut slots: Vec<Option<(f64, u64)>> = vec![None; self.population.len()];
        for s in scored {
            let i = self
                .index_of(s.id)
                .ok_or(OptimError::UnknownCandidate(s.id))?;
            if !s.fitness.is_finite() {
                return Err(OptimError::NonFiniteFitness {
                    id: s.id,
                    value: s.fitness,
                });
            }
            if s.fitness <= -1.0 {
                return Err(OptimError::FitnessOutOfDomain {
                    id: s.id,
                    value: s.fitness,
                    domain: "NEAT maximises 1/(1+F): F must be > -1".into(),
                });
            }
            if slots[i].is_some() {
                return Err(OptimError::DuplicateCandidate(s.id));
            }
            slots[i] = Some((s.fitness, s.tie_break));
        }
        // Every slot is filled: the count matched and there were no
        // duplicates or strangers.
        let raw: Vec<(f64, u64)> = slots.into_iter().flatten().collect();
        let fits: Vec<Fit> = raw
            .iter()
            .zip(&self.population)
            .map(|(&(f, tie), m)| Fit {
                f: 1.0 / (1.0 + f),
                tie,
                id: m.id.0,
            })
            .collect();
        let mut top = 0;
        for i in 1..fits.len() {
            if rank(&fits[i], &fits[top]) == Ordering::Less {
                top = i;
            }
        }
        let (best_raw, _) = raw[top];
        if self.best.as_ref().is_none_or(|b| best_raw < b.raw_fitness) {
            self.best = Some(BestSoFar {
                id: self.population[top].id,
                genome: self.population[top].genome.clone(),
                raw_fitness: best_raw,
                generation: self.generation,
            });
        }
        self.last_stats = Some(GenerationStats {
            generation: self.generation,
            best_raw_fitness: best_raw,
            species: self.species.len(),
            threshold: self.threshold,
            best_hidden_nodes: self.population[top].genome.hidden_nodes(),
        });
        self.evaluations += fits.len() as u64;
        self.reproduce(&fits);
        self.asked = false;
        Ok(())
    }

    /// NEAT has no stop condition of its own: budgets belong to the loop.
    fn stop(&self) -> Option<StopReason> {
        None
    }

    fn generation(&self) -> u64 {
        self.generation
    }

    fn evaluations(&self) -> u64 {
        self.evaluations
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A `stanley2002` NEAT of `pop` genomes split by hand into species of
    /// the given sizes (in index order) at generation 20, every species and
    /// the population last improved in generation 20, every fitness 0.5
    /// (so members rank in index order).
    fn split(pop: usize, sizes: &[usize], over: &str) -> (Neat, Vec<Fit>) {
        let over: toml::Table =
            toml::from_str(&format!("population_size = {pop}\n{over}")).unwrap();
        let params = NeatParams::from_preset("stanley2002", Some(&over)).unwrap();
        let mut n = Neat::new(params, 2, 1, 1).unwrap();
        let mut start = 0;
        let mut species = Vec::new();
        for (k, &size) in sizes.iter().enumerate() {
            species.push(Species {
                id: k as u32,
                representative: n.population[start].genome.clone(),
                members: (start..start + size).collect(),
                best_fitness: 0.5,
                last_improved: 20,
            });
            start += size;
        }
        assert_eq!(start, pop);
        n.species = species;
        n.generation = 20;
        n.population_best = 0.5;
        n.population_last_improved = 20;
        let fits = (0..pop)
            .map(|i| Fit {
                f: 0.5,
                tie: i as u64,
                id: i as u64,
            })
            .collect();
        (n, fits)
    }

    #[test]
    fn a_stagnant_species_fitness_is_multiplied_by_the_penalty() {
        // Species 1 has not improved for 20 >= 15 generations.
        for (penalty, want) in [(0.0, vec![10, 0]), (0.25, vec![8, 2]), (1.0, vec![5, 5])] {
            let (mut n, fits) = split(10, &[5, 5], &format!("stagnation_penalty = {penalty}"));
            n.species[1].last_improved = 0;
            assert_eq!(n.plan(&fits, 0), (want, vec![0, 0]), "penalty {penalty}");
        }
    }

    #[test]
    fn the_best_species_is_spared_the_stagnation_rule_only_if_told() {
        // Species 0 (the best) and 1 are stagnant, species 2 is not.
        let plan = |over: &str, all_stagnant: bool| {
            let (mut n, fits) = split(100, &[40, 30, 30], over);
            n.species[0].last_improved = 0;
            n.species[1].last_improved = 0;
            if all_stagnant {
                n.species[2].last_improved = 0;
            }
            n.plan(&fits, 0).0
        };
        assert_eq!(plan("", false), vec![50, 0, 50]);
        assert_eq!(
            plan("stagnation_spares_best = false", false),
            vec![0, 0, 100]
        );
        // 100 x (0.2, 0.2, 1) / 1.4 = 14.29, 14.29, 71.43; the one left
        // over goes to the largest remainder.
        assert_eq!(
            plan(
                "stagnation_spares_best = false\nstagnation_penalty = 0.2",
                false
            ),
            vec![14, 14, 72]
        );
        // Nobody may reproduce: the best species gets the population.
        assert_eq!(
            plan("stagnation_spares_best = false", true),
            vec![100, 0, 0]
        );
    }

    #[test]
    fn population_stagnation_leaves_the_two_best_species() {
        let over = "population_stagnation_generations = 20";
        for delta in [false, true] {
            let (mut n, mut fits) =
                split(11, &[3, 4, 4], &format!("{over}\ndelta_coding = {delta}"));
            // Champions: species 1 best, then species 2, then species 0.
            fits[3].f = 0.9;
            fits[7].f = 0.8;
            for s in &mut n.species {
                s.last_improved = 0;
            }
            n.population_last_improved = 0;
            let (counts, supers) = n.plan(&fits, 1);
            assert_eq!(counts.iter().sum::<usize>(), 11);
            assert_eq!(counts[0], 0, "delta coding {delta}");
            assert_eq!(n.population_last_improved, 20, "the counter restarts");
            if delta {
                assert_eq!(counts, vec![0, 5, 6]);
                assert_eq!(supers, counts, "all of them super-champion clones");
                let improved: Vec<u64> = n.species.iter().map(|s| s.last_improved).collect();
                assert_eq!(improved, vec![0, 20, 20]);
            } else {
                assert_eq!(supers, vec![0, 0, 0]);
            }
        }
        // A single species gets everything.
        let (mut n, fits) = split(11, &[11], &format!("{over}\ndelta_coding = true"));
        n.population_last_improved = 0;
        assert_eq!(n.plan(&fits, 0), (vec![11], vec![11]));
    }
}
