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
//!   offspring unless it holds the population's best genome.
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
    DisabledGeneRule, DynamicThreshold, NeatParams, Representative, WeightMutation, PRESETS,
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
    /// sum of shared fitness) of eligible species, largest remainder.
    fn allot(&self, fits: &[Fit], eligible: &[bool]) -> Vec<usize> {
        let pop = self.params.population_size;
        let means: Vec<f64> = self
            .species
            .iter()
            .zip(eligible)
            .map(|(s, &e)| {
                if e {
                    s.members.iter().map(|&i| fits[i].f).sum::<f64>() / s.members.len() as f64
                } else {
                    0.0
                }
            })
            .collect();
        let total: f64 = means.iter().sum();
        let n_eligible = eligible.iter().filter(|&&e| e).count().max(1);
        let exact: Vec<f64> = means
            .iter()
            .zip(eligible)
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
        let mut eligible: Vec<bool> = self
            .species
            .iter()
            .enumerate()
            .map(|(k, s)| k == best_k || g - s.last_improved < p.stagnation_generations)
            .collect();
        if let Some(limit) = p.population_stagnation_generations {
            if g - self.population_last_improved >= limit {
                let mut by_top: Vec<usize> = (0..self.species.len()).collect();
                by_top.sort_by(|&a, &b| {
                    rank(
                        &fits[self.species[a].members[0]],
                        &fits[self.species[b].members[0]],
                    )
                });
                eligible = vec![false; self.species.len()];
                for &k in by_top.iter().take(2) {
                    eligible[k] = true;
                }
                self.population_last_improved = g;
            }
        }
        let counts = self.allot(fits, &eligible);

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
            if size > p.champion_copy_above {
                next.push(self.population[members[0]].genome.clone());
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
