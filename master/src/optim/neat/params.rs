//! NEAT's parameters: presets as TOML data (`master/presets/neat/`), every
//! value overridable by a table from an experiment file.
//!
//! ```
//! use master::optim::neat::NeatParams;
//! let overrides: toml::Table = toml::from_str("population_size = 50").unwrap();
//! let p = NeatParams::from_preset("stanley2002", Some(&overrides)).unwrap();
//! assert_eq!(p.population_size, 50);
//! assert_eq!(p.weight_coefficient, 0.4);
//! ```

use serde::{Deserialize, Serialize};

use crate::optim::OptimError;

/// The presets, by name: (name, TOML text).
pub const PRESETS: &[(&str, &str)] = &[
    (
        "stanley2002",
        include_str!("../../../presets/neat/stanley2002.toml"),
    ),
    ("p2nv", include_str!("../../../presets/neat/p2nv.toml")),
    ("tolman", include_str!("../../../presets/neat/tolman.toml")),
];

/// How each existing species' representative for the next generation's
/// speciation is chosen among its members of the previous generation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Representative {
    /// A uniformly random member (the 2002 paper).
    Random,
    /// The species' best member (what NEAT 1.2 C++ effectively does).
    Champion,
}

/// How the weights of a genome are mutated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WeightMutation {
    /// The paper: each weight perturbed with `weight_perturb_prob`, else
    /// replaced.
    Paper,
    /// NEAT 1.2 C++'s `mutate_link_weights` (see
    /// [`mutate_weights`](super::mutate_weights)); ignores
    /// `weight_perturb_prob`.
    Neat12,
}

/// How crossover treats genes disabled in a parent.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DisabledGeneRule {
    /// The paper: a gene disabled in either parent (matching, disjoint or
    /// excess) is disabled with `disabled_gene_prob`, else enabled.
    Paper,
    /// NEAT 1.2 C++: disjoint and excess genes keep their flag; a matching
    /// gene copied from one parent keeps that parent's flag and is also
    /// disabled with `disabled_gene_prob` if the other parent's is disabled;
    /// an averaged matching gene follows the paper's rule.
    Neat12,
}

/// What decides whether a species' champion is copied unchanged into the
/// next generation (when it exceeds `champion_copy_above`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ChampionCopyBy {
    /// The species' member count (the paper: "the champion of each species
    /// with more than five networks was copied").
    #[default]
    Members,
    /// The species' offspring count this generation (NEAT 1.2 C++,
    /// `Species::reproduce`: `expected_offspring > 5`).
    Offspring,
}

/// Which genes the old-gene walk of an add-node mutation (genomes with
/// fewer than `split_old_genes_below` genes) can stop on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OldGeneWalk {
    /// Only the splittable genes (enabled, not from the bias) are visited,
    /// each taken with probability 0.7.
    #[default]
    Eligible,
    /// NEAT's walk (`Genome::mutate_add_node`, the branch for small
    /// genomes): from the first splittable gene, every later gene is
    /// visited, bias genes passed over; the walk stops on each with
    /// probability 0.7, and stopping on a disabled gene adds no node.
    AllGenes,
}

/// Moves the compatibility threshold toward a target species count after
/// each speciation (Stanley and Miikkulainen 2004).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DynamicThreshold {
    /// Wanted number of species.
    pub target_species: usize,
    /// Change of `δ_t` per generation (distance units).
    pub step: f64,
    /// `δ_t` never goes below this (distance units, > 0).
    pub min_threshold: f64,
}

/// Every NEAT parameter. Probabilities are in `[0, 1]`; weights and powers
/// are in units of link weight.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NeatParams {
    /// Genomes per generation (exact).
    pub population_size: usize,

    /// `c1`, weight of excess genes in the distance.
    pub excess_coefficient: f64,
    /// `c2`, weight of disjoint genes.
    pub disjoint_coefficient: f64,
    /// `c3`, weight of the mean absolute weight difference of matching genes.
    pub weight_coefficient: f64,
    /// `δ_t`: a genome joins the first species whose representative is
    /// closer than this (initial value when `dynamic_threshold` is set).
    pub compat_threshold: f64,
    /// `N = 1` in the distance while both genomes have fewer connection genes
    /// than this; otherwise `N` is the larger genome's gene count (the paper:
    /// 20).
    pub normalise_min_genes: usize,
    /// Choice of species representatives.
    pub representative: Representative,
    /// Optional dynamic `δ_t`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dynamic_threshold: Option<DynamicThreshold>,

    /// Fraction of each species (by rank) allowed to be parents:
    /// `floor(survival_threshold * size) + 1` members, as NEAT 1.2 C++.
    pub survival_threshold: f64,
    /// A species' champion is copied unchanged into the next generation when
    /// the species has more than this many members (the paper: 5).
    pub champion_copy_above: usize,
    /// Whether `champion_copy_above` counts members or offspring.
    #[serde(default)]
    pub champion_copy_by: ChampionCopyBy,
    /// A species whose best fitness has not improved for this many
    /// generations is stagnant: its members' fitness is multiplied by
    /// `stagnation_penalty` when offspring are allotted.
    pub stagnation_generations: u64,
    /// Factor on a stagnant species' fitness when allotting offspring: 0 (the
    /// paper: "not allowed to reproduce"), NEAT 1.2 C++ 0.01.
    #[serde(default)]
    pub stagnation_penalty: f64,
    /// Whether the species holding the population's best genome is spared
    /// the stagnation rule (true before this key existed; NEAT 1.2 C++ does
    /// not spare it).
    #[serde(default = "yes")]
    pub stagnation_spares_best: bool,
    /// If set: when the population's best fitness has not improved for this
    /// many generations, only the two best species reproduce (NEAT 1.2 C++
    /// uses 20); the counter then restarts.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub population_stagnation_generations: Option<u64>,
    /// How the two best species reproduce after population stagnation:
    /// false, in proportion to their fitness as usual; true, NEAT 1.2 C++'s
    /// "delta coding": the best species gets half the population and the
    /// second the rest (the best gets all if it is alone), every child a
    /// clone of its species' champion ("super champion") whose weights are
    /// mutated (with probability 0.8, else a link is added), the last one
    /// an exact copy; both species count as improved.
    #[serde(default)]
    pub delta_coding: bool,

    /// Fraction of offspring made by mutation alone, without crossover.
    pub mutate_only_prob: f64,
    /// Probability that a crossover child is not mutated afterwards.
    pub mate_only_prob: f64,
    /// Probability that a crossover takes its second parent (that species'
    /// champion) from another species.
    pub interspecies_mate_prob: f64,
    /// Probability that a crossover averages the weights of matching genes
    /// instead of copying each from a random parent.
    pub mate_multipoint_avg_prob: f64,
    /// Probability that an inherited gene is disabled when it is disabled in
    /// either parent.
    pub disabled_gene_prob: f64,
    /// Which genes the `disabled_gene_prob` rule applies to.
    pub disabled_gene_rule: DisabledGeneRule,

    /// Probability that a mutated genome has its weights mutated.
    pub weight_mutate_prob: f64,
    /// Per-weight scheme.
    pub weight_mutation: WeightMutation,
    /// Per weight: probability of a uniform perturbation (else a new value).
    pub weight_perturb_prob: f64,
    /// Perturbations are uniform in `[-p, p]`.
    pub weight_perturb_power: f64,
    /// New values are uniform in `[-p, p]`.
    pub weight_replace_power: f64,
    /// Initial weights are uniform in `[-p, p]`.
    pub initial_weight_power: f64,
    /// A new link's weight is uniform in `[-p, p]`.
    pub new_link_weight_power: f64,
    /// If set, weights are clamped to `[-cap, cap]` after mutation.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub weight_cap: Option<f64>,

    /// Probability that a mutation adds a node (splitting an enabled link).
    pub add_node_prob: f64,
    /// Add-node mutations in genomes with fewer connection genes than this
    /// prefer old genes (a branch of NEAT's `mutate_add_node` for fewer
    /// than 15 genes, switched off in NEAT 1.2); 0 splits a uniformly
    /// chosen link.
    pub split_old_genes_below: usize,
    /// The old-gene walk's rule.
    #[serde(default)]
    pub split_old_genes_walk: OldGeneWalk,
    /// Probability that a mutation adds a link (when it did not add a node).
    pub add_link_prob: f64,
    /// Probability that an add-link mutation looks for a recurrent link
    /// (one that closes a cycle, self-loops included).
    pub recurrent_link_prob: f64,
    /// Random node pairs tried by an add-link mutation.
    pub add_link_tries: u32,
    /// Probability that a mutation toggles a random gene's enabled flag.
    pub toggle_enable_prob: f64,
    /// Probability that a mutation re-enables the first disabled gene.
    pub reenable_prob: f64,
}

fn yes() -> bool {
    true
}

fn known_presets() -> String {
    PRESETS
        .iter()
        .map(|(n, _)| *n)
        .collect::<Vec<_>>()
        .join(", ")
}

fn invalid(field: &str, message: impl Into<String>) -> OptimError {
    OptimError::InvalidOption {
        field: field.to_string(),
        message: message.into(),
    }
}

/// Merge `over` into `base`, recursing into tables.
fn merge(base: &mut toml::Table, over: &toml::Table) {
    for (k, v) in over {
        match (base.get_mut(k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            _ => {
                base.insert(k.clone(), v.clone());
            }
        }
    }
}

impl NeatParams {
    /// The preset `name` with `overrides` merged in, validated. An unknown
    /// preset, an unknown key or a value out of range is an
    /// [`OptimError::InvalidOption`] naming it.
    pub fn from_preset(name: &str, overrides: Option<&toml::Table>) -> Result<Self, OptimError> {
        let text = PRESETS
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(_, t)| *t)
            .ok_or_else(|| {
                invalid(
                    "preset",
                    format!(
                        "unknown NEAT preset `{name}`; known presets: {}",
                        known_presets()
                    ),
                )
            })?;
        let mut table: toml::Table = toml::from_str(text)
            .map_err(|e| invalid("preset", format!("preset `{name}` does not parse: {e}")))?;
        if let Some(over) = overrides {
            merge(&mut table, over);
        }
        let params = Self::deserialize(toml::Value::Table(table))
            .map_err(|e| invalid("neat", e.to_string()))?;
        params.validate()?;
        Ok(params)
    }

    /// Check every value's range.
    pub fn validate(&self) -> Result<(), OptimError> {
        if self.population_size < 2 {
            return Err(invalid("population_size", "must be at least 2"));
        }
        let probs = [
            ("survival_threshold", self.survival_threshold),
            ("mutate_only_prob", self.mutate_only_prob),
            ("mate_only_prob", self.mate_only_prob),
            ("interspecies_mate_prob", self.interspecies_mate_prob),
            ("mate_multipoint_avg_prob", self.mate_multipoint_avg_prob),
            ("disabled_gene_prob", self.disabled_gene_prob),
            ("weight_mutate_prob", self.weight_mutate_prob),
            ("weight_perturb_prob", self.weight_perturb_prob),
            ("add_node_prob", self.add_node_prob),
            ("add_link_prob", self.add_link_prob),
            ("recurrent_link_prob", self.recurrent_link_prob),
            ("toggle_enable_prob", self.toggle_enable_prob),
            ("reenable_prob", self.reenable_prob),
            ("stagnation_penalty", self.stagnation_penalty),
        ];
        for (field, p) in probs {
            if !(0.0..=1.0).contains(&p) {
                return Err(invalid(field, format!("is {p}, must be in [0, 1]")));
            }
        }
        let nonneg = [
            ("excess_coefficient", self.excess_coefficient),
            ("disjoint_coefficient", self.disjoint_coefficient),
            ("weight_coefficient", self.weight_coefficient),
            ("weight_perturb_power", self.weight_perturb_power),
            ("weight_replace_power", self.weight_replace_power),
            ("initial_weight_power", self.initial_weight_power),
            ("new_link_weight_power", self.new_link_weight_power),
        ];
        for (field, v) in nonneg {
            if !(v.is_finite() && v >= 0.0) {
                return Err(invalid(field, format!("is {v}, must be finite and >= 0")));
            }
        }
        if !(self.compat_threshold.is_finite() && self.compat_threshold > 0.0) {
            return Err(invalid(
                "compat_threshold",
                format!("is {}, must be finite and > 0", self.compat_threshold),
            ));
        }
        if let Some(cap) = self.weight_cap {
            if !(cap.is_finite() && cap > 0.0) {
                return Err(invalid("weight_cap", format!("is {cap}, must be > 0")));
            }
        }
        if let Some(d) = &self.dynamic_threshold {
            if d.target_species == 0 {
                return Err(invalid("dynamic_threshold.target_species", "must be >= 1"));
            }
            if !(d.step.is_finite() && d.step >= 0.0) {
                return Err(invalid(
                    "dynamic_threshold.step",
                    format!("is {}, must be >= 0", d.step),
                ));
            }
            if !(d.min_threshold.is_finite() && d.min_threshold > 0.0) {
                return Err(invalid(
                    "dynamic_threshold.min_threshold",
                    format!("is {}, must be > 0", d.min_threshold),
                ));
            }
        }
        if self.stagnation_generations == 0 {
            return Err(invalid("stagnation_generations", "must be >= 1"));
        }
        if self.population_stagnation_generations == Some(0) {
            return Err(invalid("population_stagnation_generations", "must be >= 1"));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_preset_parses_and_validates() {
        for (name, _) in PRESETS {
            let p = NeatParams::from_preset(name, None).unwrap();
            p.validate().unwrap();
        }
        let s = NeatParams::from_preset("stanley2002", None).unwrap();
        assert_eq!(s.weight_mutate_prob, 0.9, "NEAT 1.2's test.ne");
        assert_eq!(
            (
                s.champion_copy_by,
                s.stagnation_penalty,
                s.stagnation_spares_best,
                s.delta_coding,
                s.split_old_genes_walk
            ),
            (
                ChampionCopyBy::Members,
                0.0,
                true,
                false,
                OldGeneWalk::Eligible
            )
        );
        assert_eq!(
            (
                s.excess_coefficient,
                s.disjoint_coefficient,
                s.weight_coefficient
            ),
            (1.0, 1.0, 0.4)
        );
        assert_eq!(
            (s.compat_threshold, s.add_node_prob, s.add_link_prob),
            (3.0, 0.03, 0.05)
        );
        let p = NeatParams::from_preset("p2nv", None).unwrap();
        assert_eq!(
            (
                p.population_size,
                p.weight_coefficient,
                p.compat_threshold,
                p.add_link_prob
            ),
            (1000, 3.0, 4.0, 0.3)
        );
        let t = NeatParams::from_preset("tolman", None).unwrap();
        assert_eq!(t.population_size, 500);
        assert_eq!(t.weight_mutate_prob, 0.8);
        assert_eq!(t.dynamic_threshold.unwrap().target_species, 10);
    }

    #[test]
    fn unknown_preset_lists_the_presets() {
        let err = NeatParams::from_preset("nope", None).unwrap_err();
        let msg = err.to_string();
        assert!(
            msg.contains("nope") && msg.contains("stanley2002, p2nv, tolman"),
            "{msg}"
        );
    }

    #[test]
    fn overrides_merge_and_unknown_keys_are_refused() {
        let over: toml::Table =
            toml::from_str("add_node_prob = 0.5\n[dynamic_threshold]\nstep = 0.1").unwrap();
        let t = NeatParams::from_preset("tolman", Some(&over)).unwrap();
        assert_eq!(t.add_node_prob, 0.5);
        let d = t.dynamic_threshold.unwrap();
        assert_eq!((d.step, d.target_species), (0.1, 10));

        let bad: toml::Table = toml::from_str("add_nod_prob = 0.5").unwrap();
        let msg = NeatParams::from_preset("stanley2002", Some(&bad))
            .unwrap_err()
            .to_string();
        assert!(msg.contains("add_nod_prob"), "{msg}");

        let range: toml::Table = toml::from_str("add_link_prob = 1.5").unwrap();
        assert_eq!(
            NeatParams::from_preset("stanley2002", Some(&range)),
            Err(OptimError::InvalidOption {
                field: "add_link_prob".into(),
                message: "is 1.5, must be in [0, 1]".into()
            })
        );
    }
}
