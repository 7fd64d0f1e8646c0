//! The NEAT genome: node genes and connection genes with innovation numbers,
//! the innovation registry, the compatibility distance, crossover and the
//! mutations (Stanley and Miikkulainen 2002, section 3).

use std::collections::BTreeMap;

use rand::Rng;
use serde::{Deserialize, Serialize};

use common::{NeatLink, NeatNetworkDesc, NeatNode, NeatNodeKind};

use super::params::{DisabledGeneRule, NeatParams, OldGeneWalk, WeightMutation};

/// A node gene.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct NodeGene {
    pub id: u32,
    pub kind: NeatNodeKind,
}

/// A connection gene; `innovation` is its historical marking.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ConnGene {
    pub innovation: u32,
    pub from: u32,
    pub to: u32,
    pub weight: f64,
    pub enabled: bool,
}

/// A genome. Invariants: `nodes` sorted by id, `conns` sorted by innovation,
/// at most one connection gene per `(from, to)`, every endpoint a node.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NeatGenome {
    pub nodes: Vec<NodeGene>,
    pub conns: Vec<ConnGene>,
}

/// Hands out innovation numbers and node ids. Within one generation the same
/// structural mutation gets the same numbers: adding a link `from -> to`
/// always gets one innovation, splitting the link with innovation `i` always
/// gets one node id and one pair of innovations. The memory of mutations is
/// cleared at each generation ([`InnovationRegistry::new_generation`]); the
/// counters are never reset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InnovationRegistry {
    next_innovation: u32,
    next_node: u32,
    /// `(from << 32) | to` -> innovation, this generation (an integer key,
    /// so that the registry is a JSON object).
    links: BTreeMap<u64, u32>,
    /// split innovation -> (new node, innovation of in-link, of out-link).
    splits: BTreeMap<u32, (u32, u32, u32)>,
}

impl InnovationRegistry {
    /// A registry whose first free numbers are given.
    pub fn new(next_innovation: u32, next_node: u32) -> Self {
        Self {
            next_innovation,
            next_node,
            links: BTreeMap::new(),
            splits: BTreeMap::new(),
        }
    }

    /// Forget this generation's mutations.
    pub fn new_generation(&mut self) {
        self.links.clear();
        self.splits.clear();
    }

    /// The innovation of a new link `from -> to`.
    pub fn link(&mut self, from: u32, to: u32) -> u32 {
        let next = &mut self.next_innovation;
        let key = (u64::from(from) << 32) | u64::from(to);
        *self.links.entry(key).or_insert_with(|| {
            let i = *next;
            *next += 1;
            i
        })
    }

    /// The node id and the in- and out-link innovations for splitting the
    /// link with innovation `innovation`.
    pub fn split(&mut self, innovation: u32) -> (u32, u32, u32) {
        if let Some(&s) = self.splits.get(&innovation) {
            return s;
        }
        let s = (
            self.next_node,
            self.next_innovation,
            self.next_innovation + 1,
        );
        self.next_node += 1;
        self.next_innovation += 2;
        self.splits.insert(innovation, s);
        s
    }

    /// The next innovation number that would be handed out.
    pub fn next_innovation(&self) -> u32 {
        self.next_innovation
    }

    /// The next node id that would be handed out.
    pub fn next_node(&self) -> u32 {
        self.next_node
    }
}

fn uniform<R: Rng>(rng: &mut R, power: f64) -> f64 {
    if power == 0.0 {
        0.0
    } else {
        rng.random_range(-power..=power)
    }
}

impl NeatGenome {
    /// The initial genome: inputs `0..n_in`, the bias `n_in`, outputs
    /// `n_in+1 ..= n_in+n_out`, fully connected (inputs and bias to every
    /// output) with innovations `0..(n_in+1)*n_out` in (source, output)
    /// order, weights uniform in `[-power, power]`.
    pub fn initial<R: Rng>(n_inputs: usize, n_outputs: usize, power: f64, rng: &mut R) -> Self {
        let mut nodes = Vec::with_capacity(n_inputs + 1 + n_outputs);
        for i in 0..n_inputs {
            nodes.push(NodeGene {
                id: i as u32,
                kind: NeatNodeKind::Input,
            });
        }
        nodes.push(NodeGene {
            id: n_inputs as u32,
            kind: NeatNodeKind::Bias,
        });
        for o in 0..n_outputs {
            nodes.push(NodeGene {
                id: (n_inputs + 1 + o) as u32,
                kind: NeatNodeKind::Output,
            });
        }
        let mut conns = Vec::with_capacity((n_inputs + 1) * n_outputs);
        for s in 0..=n_inputs {
            for o in 0..n_outputs {
                conns.push(ConnGene {
                    innovation: conns.len() as u32,
                    from: s as u32,
                    to: (n_inputs + 1 + o) as u32,
                    weight: uniform(rng, power),
                    enabled: true,
                });
            }
        }
        Self { nodes, conns }
    }

    /// The first free innovation and node id after [`NeatGenome::initial`].
    pub fn initial_counters(n_inputs: usize, n_outputs: usize) -> (u32, u32) {
        (
            ((n_inputs + 1) * n_outputs) as u32,
            (n_inputs + 1 + n_outputs) as u32,
        )
    }

    /// Hidden node genes.
    pub fn hidden_nodes(&self) -> usize {
        self.nodes
            .iter()
            .filter(|n| n.kind == NeatNodeKind::Hidden)
            .count()
    }

    /// Enabled connection genes.
    pub fn enabled_links(&self) -> usize {
        self.conns.iter().filter(|c| c.enabled).count()
    }

    /// The network description that workers receive (nodes by id, links in
    /// innovation order, disabled ones included and flagged).
    pub fn to_desc(&self) -> NeatNetworkDesc {
        NeatNetworkDesc {
            nodes: self
                .nodes
                .iter()
                .map(|n| NeatNode {
                    id: n.id,
                    kind: n.kind,
                })
                .collect(),
            links: self
                .conns
                .iter()
                .map(|c| NeatLink {
                    from: c.from,
                    to: c.to,
                    weight: c.weight,
                    enabled: c.enabled,
                })
                .collect(),
        }
    }

    /// The genome as JSON (innovation numbers included).
    pub fn to_json(&self) -> String {
        // A genome holds only numbers, enums and booleans: serialising it
        // cannot fail.
        serde_json::to_string(self).unwrap_or_default()
    }

    /// Whether any enabled link closes a cycle (self-loops included).
    pub fn has_cycle(&self) -> bool {
        let enabled: Vec<(u32, u32)> = self
            .conns
            .iter()
            .filter(|c| c.enabled)
            .map(|c| (c.from, c.to))
            .collect();
        enabled
            .iter()
            .any(|&(f, t)| f == t || reaches(&enabled, t, f))
    }

    fn kind_of(&self, id: u32) -> Option<NeatNodeKind> {
        self.nodes
            .binary_search_by_key(&id, |n| n.id)
            .ok()
            .map(|i| self.nodes[i].kind)
    }

    fn has_link(&self, from: u32, to: u32) -> bool {
        self.conns.iter().any(|c| c.from == from && c.to == to)
    }

    fn insert_conn(&mut self, conn: ConnGene) {
        let pos = self
            .conns
            .partition_point(|c| c.innovation < conn.innovation);
        self.conns.insert(pos, conn);
    }

    fn insert_node(&mut self, node: NodeGene) {
        if let Err(pos) = self.nodes.binary_search_by_key(&node.id, |n| n.id) {
            self.nodes.insert(pos, node);
        }
    }
}

/// Whether `target` is reachable from `start` over `links` (all of them).
fn reaches(links: &[(u32, u32)], start: u32, target: u32) -> bool {
    let mut stack = vec![start];
    let mut seen = std::collections::BTreeSet::new();
    while let Some(n) = stack.pop() {
        if n == target {
            return true;
        }
        if !seen.insert(n) {
            continue;
        }
        for &(f, t) in links {
            if f == n && !seen.contains(&t) {
                stack.push(t);
            }
        }
    }
    false
}

/// The compatibility distance `δ = c1·E/N + c2·D/N + c3·W̄` of the paper
/// (eq. 1): `E` excess and `D` disjoint connection genes (by innovation),
/// `W̄` the mean absolute weight difference of matching genes (disabled ones
/// included; 0 when none match), `N = 1` while both genomes have fewer than
/// `normalise_min_genes` connection genes, otherwise the larger genome's
/// connection-gene count.
pub fn distance(a: &NeatGenome, b: &NeatGenome, p: &NeatParams) -> f64 {
    let (ca, cb) = (&a.conns, &b.conns);
    let (mut i, mut j) = (0, 0);
    let (mut disjoint, mut matching, mut wdiff) = (0usize, 0usize, 0.0f64);
    while i < ca.len() && j < cb.len() {
        let (x, y) = (ca[i].innovation, cb[j].innovation);
        if x == y {
            matching += 1;
            wdiff += (ca[i].weight - cb[j].weight).abs();
            i += 1;
            j += 1;
        } else if x < y {
            disjoint += 1;
            i += 1;
        } else {
            disjoint += 1;
            j += 1;
        }
    }
    let excess = (ca.len() - i) + (cb.len() - j);
    let larger = ca.len().max(cb.len());
    let n = if larger < p.normalise_min_genes {
        1.0
    } else {
        larger as f64
    };
    let wbar = if matching > 0 {
        wdiff / matching as f64
    } else {
        0.0
    };
    p.excess_coefficient * excess as f64 / n
        + p.disjoint_coefficient * disjoint as f64 / n
        + p.weight_coefficient * wbar
}

/// Crossover aligned by innovation: matching genes from either parent at
/// random (or, with `average`, the mean weight), disjoint and excess genes
/// from `fitter` only. A gene disabled in either parent is disabled in the
/// child with probability `disabled_gene_prob`, else enabled
/// ([`DisabledGeneRule::Paper`]; see [`DisabledGeneRule::Neat12`] for the
/// C++ variant). A gene whose
/// `(from, to)` the child already has (the same link invented in two
/// generations) is skipped. The child has every input, bias and output node
/// and the endpoints of its links.
pub fn crossover<R: Rng>(
    fitter: &NeatGenome,
    other: &NeatGenome,
    average: bool,
    p: &NeatParams,
    rng: &mut R,
) -> NeatGenome {
    let mut conns: Vec<ConnGene> = Vec::with_capacity(fitter.conns.len());
    let mut j = 0;
    for g in &fitter.conns {
        while j < other.conns.len() && other.conns[j].innovation < g.innovation {
            j += 1;
        }
        let mut child = *g;
        if let Some(h) = other.conns.get(j).filter(|h| h.innovation == g.innovation) {
            let mut chosen_enabled = g.enabled;
            if average {
                child.weight = 0.5 * (g.weight + h.weight);
            } else if rng.random_bool(0.5) {
                child.weight = h.weight;
                chosen_enabled = h.enabled;
            }
            if !g.enabled || !h.enabled {
                let disable = rng.random_bool(p.disabled_gene_prob);
                child.enabled = match p.disabled_gene_rule {
                    DisabledGeneRule::Paper => !disable,
                    // Averaging starts from an enabled gene; copying keeps
                    // the copied gene's flag unless disabled here.
                    DisabledGeneRule::Neat12 if average => !disable,
                    DisabledGeneRule::Neat12 => chosen_enabled && !disable,
                };
            }
        } else if !g.enabled && p.disabled_gene_rule == DisabledGeneRule::Paper {
            child.enabled = !rng.random_bool(p.disabled_gene_prob);
        }
        conns.push(child);
    }
    // The same link invented in two generations has two innovations: keep
    // the first (rare, so checked on a sorted copy first).
    let key = |c: &ConnGene| (u64::from(c.from) << 32) | u64::from(c.to);
    let mut keys: Vec<u64> = conns.iter().map(key).collect();
    keys.sort_unstable();
    if keys.windows(2).any(|w| w[0] == w[1]) {
        let mut seen = std::collections::BTreeSet::new();
        conns.retain(|c| seen.insert(key(c)));
    }
    let mut used: Vec<u32> = conns.iter().flat_map(|c| [c.from, c.to]).collect();
    used.sort_unstable();
    used.dedup();
    let nodes: Vec<NodeGene> = fitter
        .nodes
        .iter()
        .filter(|n| n.kind != NeatNodeKind::Hidden || used.binary_search(&n.id).is_ok())
        .copied()
        .collect();
    NeatGenome { nodes, conns }
}

/// Mutate in place, NEAT 1.2's way: add a node with `add_node_prob`; else add
/// a link with `add_link_prob`; else mutate the weights with
/// `weight_mutate_prob`, toggle a gene with `toggle_enable_prob` and
/// re-enable the first disabled gene with `reenable_prob`.
pub fn mutate<R: Rng>(
    g: &mut NeatGenome,
    reg: &mut InnovationRegistry,
    p: &NeatParams,
    rng: &mut R,
) {
    if rng.random_bool(p.add_node_prob) {
        add_node(g, reg, p, rng);
    } else if rng.random_bool(p.add_link_prob) {
        add_link(g, reg, p, rng);
    } else {
        if rng.random_bool(p.weight_mutate_prob) {
            mutate_weights(g, p, rng);
        }
        if rng.random_bool(p.toggle_enable_prob) && !g.conns.is_empty() {
            let k = rng.random_range(0..g.conns.len());
            g.conns[k].enabled = !g.conns[k].enabled;
        }
        if rng.random_bool(p.reenable_prob) {
            if let Some(c) = g.conns.iter_mut().find(|c| !c.enabled) {
                c.enabled = true;
            }
        }
    }
}

/// Each weight: with `weight_perturb_prob` add a uniform `±weight_perturb_power`
/// perturbation, otherwise draw a new value uniform in
/// `±weight_replace_power`; then clamp to `weight_cap` if set.
///
/// With [`WeightMutation::Neat12`] the per-weight choice is NEAT 1.2's
/// instead: half of the mutated genomes are shaken "severely" (each weight
/// perturbed with probability 0.7, replaced with 0.2, kept with 0.1); in the
/// others, the last 20% of the genes of a genome of at least 10 genes are
/// perturbed with 0.5, replaced with 0.2 (kept with 0.3), and the rest are
/// perturbed.
pub fn mutate_weights<R: Rng>(g: &mut NeatGenome, p: &NeatParams, rng: &mut R) {
    let severe = p.weight_mutation == WeightMutation::Neat12 && rng.random_bool(0.5);
    let total = g.conns.len();
    for (k, c) in g.conns.iter_mut().enumerate() {
        // (perturb, replace) probabilities for this weight.
        let (perturb, replace) = match p.weight_mutation {
            WeightMutation::Paper => (p.weight_perturb_prob, 1.0 - p.weight_perturb_prob),
            WeightMutation::Neat12 if severe => (0.7, 0.2),
            WeightMutation::Neat12 if total >= 10 && k as f64 > 0.8 * total as f64 => (0.5, 0.2),
            WeightMutation::Neat12 => (1.0, 0.0),
        };
        let u: f64 = rng.random();
        if u < perturb {
            c.weight += uniform(rng, p.weight_perturb_power);
        } else if u < perturb + replace {
            c.weight = uniform(rng, p.weight_replace_power);
        }
        if let Some(cap) = p.weight_cap {
            c.weight = c.weight.clamp(-cap, cap);
        }
    }
}

/// Split a uniformly chosen enabled link not leaving the bias node (as NEAT
/// 1.2): the old link is disabled, the link into the new node gets weight 1,
/// the link out of it the old weight. Returns whether a node was added.
///
/// In a genome with fewer than `p.split_old_genes_below` connection genes
/// the choice is biased toward old genes, as a branch of NEAT's C++ code
/// (switched off in NEAT 1.2, kept here: it matters on XOR): eligible genes are
/// visited in innovation order and each is taken with probability 0.7; if
/// none is taken, no node is added ([`OldGeneWalk::Eligible`]; see
/// [`OldGeneWalk::AllGenes`] for NEAT's walk).
pub fn add_node<R: Rng>(
    g: &mut NeatGenome,
    reg: &mut InnovationRegistry,
    p: &NeatParams,
    rng: &mut R,
) -> bool {
    let candidates: Vec<usize> = (0..g.conns.len())
        .filter(|&k| g.conns[k].enabled && g.kind_of(g.conns[k].from) != Some(NeatNodeKind::Bias))
        .collect();
    if candidates.is_empty() {
        return false;
    }
    let k = if g.conns.len() < p.split_old_genes_below {
        match p.split_old_genes_walk {
            OldGeneWalk::Eligible => match candidates.iter().find(|_| rng.random_bool(0.7)) {
                Some(&k) => k,
                None => return false,
            },
            OldGeneWalk::AllGenes => {
                let from_bias = |k: usize| g.kind_of(g.conns[k].from) == Some(NeatNodeKind::Bias);
                let mut k = candidates[0];
                // Pass on with probability 0.3, always past bias genes.
                while k < g.conns.len() && (!rng.random_bool(0.7) || from_bias(k)) {
                    k += 1;
                }
                if k == g.conns.len() || !g.conns[k].enabled {
                    return false;
                }
                k
            }
        }
    } else {
        candidates[rng.random_range(0..candidates.len())]
    };
    let old = g.conns[k];
    let (node, in_innov, out_innov) = reg.split(old.innovation);
    if g.kind_of(node).is_some() {
        return false;
    }
    g.conns[k].enabled = false;
    g.insert_node(NodeGene {
        id: node,
        kind: NeatNodeKind::Hidden,
    });
    g.insert_conn(ConnGene {
        innovation: in_innov,
        from: old.from,
        to: node,
        weight: 1.0,
        enabled: true,
    });
    g.insert_conn(ConnGene {
        innovation: out_innov,
        from: node,
        to: old.to,
        weight: old.weight,
        enabled: true,
    });
    true
}

/// Add a link between a random pair of nodes not yet linked (the target not
/// an input or the bias), trying up to `add_link_tries` pairs. With
/// `recurrent_link_prob` the attempt looks for a link that closes a cycle
/// (a self-loop or a link back to an ancestor), otherwise for one that does
/// not. The weight is uniform in `±new_link_weight_power`. Returns whether a
/// link was added.
pub fn add_link<R: Rng>(
    g: &mut NeatGenome,
    reg: &mut InnovationRegistry,
    p: &NeatParams,
    rng: &mut R,
) -> bool {
    let recurrent = rng.random_bool(p.recurrent_link_prob);
    let targets: Vec<u32> = g
        .nodes
        .iter()
        .filter(|n| matches!(n.kind, NeatNodeKind::Hidden | NeatNodeKind::Output))
        .map(|n| n.id)
        .collect();
    if targets.is_empty() {
        return false;
    }
    let all: Vec<(u32, u32)> = g.conns.iter().map(|c| (c.from, c.to)).collect();
    for _ in 0..p.add_link_tries {
        let from = g.nodes[rng.random_range(0..g.nodes.len())].id;
        let to = targets[rng.random_range(0..targets.len())];
        if g.has_link(from, to) {
            continue;
        }
        let closes_cycle = from == to || reaches(&all, to, from);
        if closes_cycle != recurrent {
            continue;
        }
        let innovation = reg.link(from, to);
        let weight = uniform(rng, p.new_link_weight_power);
        g.insert_conn(ConnGene {
            innovation,
            from,
            to,
            weight,
            enabled: true,
        });
        return true;
    }
    false
}
