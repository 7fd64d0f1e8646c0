//! The NEAT network phenotype (SPEC §8): a plain description that a wire
//! message can carry, validated into a compiled network.
//!
//! Update semantics, once per step: nodes are updated in a fixed order. The
//! order comes from a depth-first search from the input and bias nodes (then
//! from any node not yet reached), visiting nodes in ascending id and each
//! node's outgoing links in ascending target id. Links the search finds
//! closing a cycle (back edges, self-loops included) carry the value their
//! source had at the *previous* step; every other link carries the value of
//! *this* step. Non-input nodes are then updated in a topological order of the
//! forward links (ties by ascending id), in place: a back edge's source always
//! comes after its target in that order, so reading the array in place gives
//! exactly those semantics.
//!
//! Hidden and output nodes use NEAT's steepened sigmoid `1/(1 + e^(-4.9 z))`,
//! computed as `0.5 + 0.5 * tanh(2.45 z)` (the same function) with the
//! project's own [`crate::controller::tanh::tanh`]: pure `f32` arithmetic in a
//! fixed order, no `libm` call, so the result does not depend on the C
//! library or on which of its code paths (FMA or not) the CPU selects, and
//! the lane kernels compute bitwise the same values. Its absolute error
//! against the exact sigmoid is below [`SIGMOID_MAX_ABS_ERROR`] (tested).
//! The `i`-th input node in ascending id order reads input `i`; outputs are
//! likewise taken in ascending id order. A bias node reads 1.

use std::cmp::Reverse;
use std::collections::BinaryHeap;

use serde::{Deserialize, Serialize};

/// The role of a node gene.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum NeatNodeKind {
    Input,
    Bias,
    Hidden,
    Output,
}

/// A node of a [`NeatNetworkDesc`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct NeatNode {
    pub id: u32,
    pub kind: NeatNodeKind,
}

/// A link of a [`NeatNetworkDesc`]; disabled links are ignored.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct NeatLink {
    pub from: u32,
    pub to: u32,
    pub weight: f64,
    pub enabled: bool,
}

/// A NEAT network as plain data: what a NEAT genome exports and what a
/// worker receives.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct NeatNetworkDesc {
    pub nodes: Vec<NeatNode>,
    pub links: Vec<NeatLink>,
}

/// Size caps, so that a hostile or broken description cannot exhaust memory.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct NeatLimits {
    pub max_nodes: usize,
    pub max_links: usize,
}

impl Default for NeatLimits {
    fn default() -> Self {
        Self {
            max_nodes: 10_000,
            max_links: 100_000,
        }
    }
}

/// Why a description was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum NetError {
    #[error("neat network has {got} nodes, over the cap of {cap}")]
    TooManyNodes { got: usize, cap: usize },
    #[error("neat network has {got} links, over the cap of {cap}")]
    TooManyLinks { got: usize, cap: usize },
    #[error("neat network: duplicate node id {0}")]
    DuplicateNode(u32),
    #[error("neat network: link {index} refers to unknown node {node}")]
    DanglingLink { index: usize, node: u32 },
    #[error("neat network: link {index} ends at input or bias node {node}")]
    LinkIntoInput { index: usize, node: u32 },
    #[error("neat network: links {first} and {second} both join {from} -> {to}")]
    DuplicateLink {
        first: usize,
        second: usize,
        from: u32,
        to: u32,
    },
    #[error("neat network: link {index} has non-finite weight {weight}")]
    NonFiniteWeight { index: usize, weight: f64 },
    #[error("neat network has {got} input nodes, expected {expected}")]
    WrongInputs { got: usize, expected: usize },
    #[error("neat network has {got} output nodes, expected {expected}")]
    WrongOutputs { got: usize, expected: usize },
    #[error("neat network has {0} bias nodes, at most 1 is allowed")]
    TooManyBias(usize),
}

/// A compiled network's tables, borrowed (see [`NeatNetwork::plan`]).
#[derive(Debug, Clone, Copy)]
pub struct NeatPlan<'a> {
    pub inputs: &'a [u32],
    pub bias: Option<u32>,
    pub outputs: &'a [u32],
    pub order: &'a [u32],
    pub incoming: &'a [u32],
    pub sources: &'a [u32],
    pub weights: &'a [f32],
    pub nodes: usize,
}

/// A validated, compiled NEAT network with its activation state.
#[derive(Debug, Clone, PartialEq)]
pub struct NeatNetwork {
    /// Dense node index of each input, in input order.
    inputs: Vec<u32>,
    /// Dense index of the bias node, if any.
    bias: Option<u32>,
    /// Dense node index of each output, in output order.
    outputs: Vec<u32>,
    /// Non-input nodes in update order.
    order: Vec<u32>,
    /// `incoming[k]..incoming[k+1]` indexes `sources`/`weights` for `order[k]`.
    incoming: Vec<u32>,
    sources: Vec<u32>,
    weights: Vec<f32>,
    /// Node values: this step's for updated nodes, the previous step's for the
    /// rest.
    values: Vec<f32>,
    hidden: usize,
}

/// Tested bound on `|steepened_sigmoid(z) - 1/(1 + e^(-4.9 z))|`.
pub const SIGMOID_MAX_ABS_ERROR: f64 = 4e-7;

/// NEAT's steepened sigmoid `1/(1 + e^(-4.9 z))`, as
/// `0.5 + 0.5 * tanh(2.45 z)` in this order of `f32` operations (each
/// rounded separately).
#[inline(always)]
pub fn steepened_sigmoid(z: f32) -> f32 {
    0.5 + 0.5 * crate::controller::tanh::tanh(2.45 * z)
}

/// The nodes' ids and their dense indices (ranks in ascending id order):
/// a table indexed by id when the ids are small (as NEAT's are), else the
/// sorted ids, searched.
enum NodeIds {
    Table(Vec<u32>),
    Sorted(Vec<u32>),
}

impl NodeIds {
    /// The ids of `desc`'s nodes and each dense index's kind; the first node
    /// (in `desc` order) repeating an earlier id is refused.
    fn new(desc: &NeatNetworkDesc) -> Result<(Self, Vec<NeatNodeKind>), NetError> {
        let nodes = &desc.nodes;
        let max_id = nodes.iter().map(|n| n.id as usize).max().unwrap_or(0);
        if max_id < 8 * nodes.len() + 1024 {
            // table[id]: the node's position in `desc`, then its rank.
            let mut table = vec![u32::MAX; max_id + 1];
            for (at, node) in nodes.iter().enumerate() {
                if table[node.id as usize] != u32::MAX {
                    return Err(NetError::DuplicateNode(node.id));
                }
                table[node.id as usize] = at as u32;
            }
            let mut kinds = Vec::with_capacity(nodes.len());
            for slot in table.iter_mut().filter(|s| **s != u32::MAX) {
                kinds.push(nodes[*slot as usize].kind);
                *slot = kinds.len() as u32 - 1;
            }
            return Ok((Self::Table(table), kinds));
        }
        let mut ids: Vec<(u32, u32)> = (nodes.iter().enumerate())
            .map(|(at, node)| (node.id, at as u32))
            .collect();
        ids.sort_unstable();
        // Of the nodes repeating an earlier id, the first in `desc` order.
        let repeat = (ids.windows(2))
            .filter(|w| w[0].0 == w[1].0)
            .min_by_key(|w| w[1].1);
        if let Some(w) = repeat {
            return Err(NetError::DuplicateNode(w[1].0));
        }
        let kinds = (ids.iter())
            .map(|&(_, at)| nodes[at as usize].kind)
            .collect();
        Ok((
            Self::Sorted(ids.into_iter().map(|(id, _)| id).collect()),
            kinds,
        ))
    }

    /// The dense index of node `id`, if there is one.
    #[inline]
    fn index(&self, id: u32) -> Option<u32> {
        match self {
            Self::Table(t) => t.get(id as usize).copied().filter(|&i| i != u32::MAX),
            Self::Sorted(ids) => ids.binary_search(&id).ok().map(|i| i as u32),
        }
    }
}

/// The (from, to) pairs of dense indices joined by a link so far: a bit per
/// pair when there are few nodes, else a set.
enum Joined {
    Bits { n: usize, bits: Vec<u64> },
    Set(std::collections::HashSet<(u32, u32)>),
}

impl Joined {
    /// Networks of up to this many nodes keep a bit per pair (128 KiB).
    const MAX_BITS_NODES: usize = 1024;

    fn new(n: usize) -> Self {
        if n <= Self::MAX_BITS_NODES {
            Self::Bits {
                n,
                bits: vec![0; (n * n).div_ceil(64)],
            }
        } else {
            Self::Set(Default::default())
        }
    }

    /// Record `(from, to)`; false if it was recorded before.
    #[inline]
    fn insert(&mut self, from: u32, to: u32) -> bool {
        match self {
            Self::Bits { n, bits } => {
                let k = from as usize * *n + to as usize;
                let (word, bit) = (k / 64, 1u64 << (k % 64));
                let new = bits[word] & bit == 0;
                bits[word] |= bit;
                new
            }
            Self::Set(set) => set.insert((from, to)),
        }
    }
}

/// Where each of `n` buckets starts when items go to the buckets `keys`
/// yields (a counting sort's offsets; `n + 1` entries, the last the total).
fn bucket_starts(n: usize, keys: impl Iterator<Item = u32>) -> Vec<usize> {
    let mut at = vec![0usize; n + 1];
    for k in keys {
        at[k as usize + 1] += 1;
    }
    for v in 0..n {
        at[v + 1] += at[v];
    }
    at
}

impl NeatNetwork {
    /// Validate `desc` (ids, references, weights, sizes, input and output
    /// counts) and compile it.
    ///
    /// The errors are reported as a scan in order would find them: the
    /// first node repeating an earlier id, then the counts, then the first
    /// link (in link order) that dangles, has a non-finite weight, ends at
    /// an input or repeats an earlier link's `(from, to)`. Compiling works
    /// on sorted arrays (no maps, one allocation per table), since each
    /// genome is compiled once per evaluation; a test checks it against a
    /// plain map-based version, networks and errors alike.
    pub fn from_desc(
        desc: &NeatNetworkDesc,
        n_inputs: usize,
        n_outputs: usize,
        limits: &NeatLimits,
    ) -> Result<Self, NetError> {
        if desc.nodes.len() > limits.max_nodes {
            return Err(NetError::TooManyNodes {
                got: desc.nodes.len(),
                cap: limits.max_nodes,
            });
        }
        if desc.links.len() > limits.max_links {
            return Err(NetError::TooManyLinks {
                got: desc.links.len(),
                cap: limits.max_links,
            });
        }
        // Dense indices in ascending id order.
        let (ids, kinds) = NodeIds::new(desc)?;
        let of_kind = |k: NeatNodeKind| -> Vec<u32> {
            (0..kinds.len() as u32)
                .filter(|&i| kinds[i as usize] == k)
                .collect()
        };
        let inputs = of_kind(NeatNodeKind::Input);
        let outputs = of_kind(NeatNodeKind::Output);
        let biases = of_kind(NeatNodeKind::Bias);
        if inputs.len() != n_inputs {
            return Err(NetError::WrongInputs {
                got: inputs.len(),
                expected: n_inputs,
            });
        }
        if outputs.len() != n_outputs {
            return Err(NetError::WrongOutputs {
                got: outputs.len(),
                expected: n_outputs,
            });
        }
        if biases.len() > 1 {
            return Err(NetError::TooManyBias(biases.len()));
        }
        let n = kinds.len();

        // Enabled links, validated.
        let mut joined = Joined::new(n);
        let mut enabled: Vec<(u32, u32, f32, usize)> = Vec::with_capacity(desc.links.len());
        for (i, link) in desc.links.iter().enumerate() {
            let from = ids.index(link.from).ok_or(NetError::DanglingLink {
                index: i,
                node: link.from,
            })?;
            let to = ids.index(link.to).ok_or(NetError::DanglingLink {
                index: i,
                node: link.to,
            })?;
            if !link.weight.is_finite() {
                return Err(NetError::NonFiniteWeight {
                    index: i,
                    weight: link.weight,
                });
            }
            if matches!(kinds[to as usize], NeatNodeKind::Input | NeatNodeKind::Bias) {
                return Err(NetError::LinkIntoInput {
                    index: i,
                    node: link.to,
                });
            }
            if !joined.insert(from, to) {
                let first = (desc.links[..i].iter())
                    .position(|l| (l.from, l.to) == (link.from, link.to))
                    .expect("a pair joined before was joined by an earlier link");
                return Err(NetError::DuplicateLink {
                    first,
                    second: i,
                    from: link.from,
                    to: link.to,
                });
            }
            if link.enabled {
                enabled.push((from, to, link.weight as f32, i));
            }
        }
        // Each node's outgoing links as (target, enabled link), ascending:
        // `out[out_at[v]..out_at[v + 1]]`.
        let out_at = bucket_starts(n, enabled.iter().map(|e| e.0));
        let mut out = vec![(0u32, 0usize); enabled.len()];
        let mut fill = out_at.clone();
        for (k, &(from, to, _, _)) in enabled.iter().enumerate() {
            out[fill[from as usize]] = (to, k);
            fill[from as usize] += 1;
        }
        for v in 0..n {
            out[out_at[v]..out_at[v + 1]].sort_unstable();
        }

        // Depth-first search classifying back edges (iterative: no recursion
        // limit on deep genomes).
        let mut back = vec![false; enabled.len()];
        let mut state = vec![0u8; n]; // 0 new, 1 on stack, 2 done
        let roots = (inputs.iter().chain(biases.iter()).copied()).chain(0..n as u32);
        let mut stack: Vec<(u32, usize)> = Vec::new();
        for root in roots {
            if state[root as usize] != 0 {
                continue;
            }
            stack.push((root, out_at[root as usize]));
            state[root as usize] = 1;
            while let Some(&mut (node, ref mut next)) = stack.last_mut() {
                if *next < out_at[node as usize + 1] {
                    let (to, link) = out[*next];
                    *next += 1;
                    match state[to as usize] {
                        0 => {
                            state[to as usize] = 1;
                            stack.push((to, out_at[to as usize]));
                        }
                        1 => back[link] = true,
                        _ => {}
                    }
                } else {
                    state[node as usize] = 2;
                    stack.pop();
                }
            }
        }

        // Kahn's algorithm over forward links, smallest index first.
        let mut indegree = vec![0usize; n];
        for (k, &(_, to, _, _)) in enabled.iter().enumerate() {
            if !back[k] {
                indegree[to as usize] += 1;
            }
        }
        let mut ready: BinaryHeap<Reverse<u32>> = (0..n as u32)
            .filter(|&i| indegree[i as usize] == 0)
            .map(Reverse)
            .collect();
        let mut topo = Vec::with_capacity(n);
        while let Some(Reverse(node)) = ready.pop() {
            topo.push(node);
            for &(to, link) in &out[out_at[node as usize]..out_at[node as usize + 1]] {
                if !back[link] {
                    indegree[to as usize] -= 1;
                    if indegree[to as usize] == 0 {
                        ready.push(Reverse(to));
                    }
                }
            }
        }
        debug_assert_eq!(topo.len(), n, "forward links form a DAG");

        // Each node's incoming links in link order: `into[into_at[v]..]`.
        let into_at = bucket_starts(n, enabled.iter().map(|e| e.1));
        let mut into = vec![(0u32, 0.0f32); enabled.len()];
        let mut fill = into_at.clone();
        for &(from, to, w, _) in &enabled {
            into[fill[to as usize]] = (from, w);
            fill[to as usize] += 1;
        }
        let order: Vec<u32> = topo
            .into_iter()
            .filter(|&i| {
                matches!(
                    kinds[i as usize],
                    NeatNodeKind::Hidden | NeatNodeKind::Output
                )
            })
            .collect();
        let mut incoming = Vec::with_capacity(order.len() + 1);
        let mut sources = Vec::with_capacity(enabled.len());
        let mut weights = Vec::with_capacity(enabled.len());
        incoming.push(0);
        for &node in &order {
            for &(from, w) in &into[into_at[node as usize]..into_at[node as usize + 1]] {
                sources.push(from);
                weights.push(w);
            }
            incoming.push(sources.len() as u32);
        }
        let hidden = kinds.iter().filter(|k| **k == NeatNodeKind::Hidden).count();
        Ok(Self {
            inputs,
            bias: biases.first().copied(),
            outputs,
            order,
            incoming,
            sources,
            weights,
            values: vec![0.0; n],
            hidden,
        })
    }

    /// Zero every node's value (the state at the start of an epoch).
    pub fn reset(&mut self) {
        self.values.iter_mut().for_each(|v| *v = 0.0);
    }

    /// One update step: read `inputs`, update every node once, write the
    /// outputs (each in `[0, 1]`).
    pub fn step(&mut self, inputs: &[f32], outputs: &mut [f32]) {
        debug_assert_eq!(inputs.len(), self.inputs.len());
        debug_assert_eq!(outputs.len(), self.outputs.len());
        for (&node, &x) in self.inputs.iter().zip(inputs) {
            self.values[node as usize] = x;
        }
        if let Some(b) = self.bias {
            self.values[b as usize] = 1.0;
        }
        for (k, &node) in self.order.iter().enumerate() {
            let (lo, hi) = (self.incoming[k] as usize, self.incoming[k + 1] as usize);
            let mut z = 0.0f32;
            for j in lo..hi {
                z += self.weights[j] * self.values[self.sources[j] as usize];
            }
            self.values[node as usize] = steepened_sigmoid(z);
        }
        for (o, &node) in outputs.iter_mut().zip(&self.outputs) {
            *o = self.values[node as usize];
        }
    }

    /// The compiled form, for the lane kernels: (dense index of each
    /// input, of the bias node, of each output; the non-input nodes in
    /// update order; `incoming[k]..incoming[k+1]` indexing `sources` and
    /// `weights` for `order[k]`; the number of nodes). [`Self::step`] is
    /// exactly: inputs and bias written, then each node of `order` set to
    /// [`steepened_sigmoid`] of `Σ weights[j] * values[sources[j]]` summed
    /// from `0.0` in `j` order.
    pub fn plan(&self) -> NeatPlan<'_> {
        NeatPlan {
            inputs: &self.inputs,
            bias: self.bias,
            outputs: &self.outputs,
            order: &self.order,
            incoming: &self.incoming,
            sources: &self.sources,
            weights: &self.weights,
            nodes: self.values.len(),
        }
    }

    /// Number of hidden nodes.
    pub fn hidden_nodes(&self) -> usize {
        self.hidden
    }

    /// Number of enabled links.
    pub fn enabled_links(&self) -> usize {
        self.weights.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::{BTreeMap, BTreeSet};

    /// The compiler as first written, with maps and a set: what
    /// [`NeatNetwork::from_desc`] must agree with.
    fn reference(
        desc: &NeatNetworkDesc,
        n_inputs: usize,
        n_outputs: usize,
        limits: &NeatLimits,
    ) -> Result<NeatNetwork, NetError> {
        if desc.nodes.len() > limits.max_nodes {
            return Err(NetError::TooManyNodes {
                got: desc.nodes.len(),
                cap: limits.max_nodes,
            });
        }
        if desc.links.len() > limits.max_links {
            return Err(NetError::TooManyLinks {
                got: desc.links.len(),
                cap: limits.max_links,
            });
        }
        // Dense indices in ascending id order.
        let mut by_id: BTreeMap<u32, NeatNodeKind> = BTreeMap::new();
        for node in &desc.nodes {
            if by_id.insert(node.id, node.kind).is_some() {
                return Err(NetError::DuplicateNode(node.id));
            }
        }
        let index: BTreeMap<u32, u32> = by_id
            .keys()
            .enumerate()
            .map(|(i, &id)| (id, i as u32))
            .collect();
        let kinds: Vec<NeatNodeKind> = by_id.values().copied().collect();
        let of_kind = |k: NeatNodeKind| -> Vec<u32> {
            (0..kinds.len() as u32)
                .filter(|&i| kinds[i as usize] == k)
                .collect()
        };
        let inputs = of_kind(NeatNodeKind::Input);
        let outputs = of_kind(NeatNodeKind::Output);
        let biases = of_kind(NeatNodeKind::Bias);
        if inputs.len() != n_inputs {
            return Err(NetError::WrongInputs {
                got: inputs.len(),
                expected: n_inputs,
            });
        }
        if outputs.len() != n_outputs {
            return Err(NetError::WrongOutputs {
                got: outputs.len(),
                expected: n_outputs,
            });
        }
        if biases.len() > 1 {
            return Err(NetError::TooManyBias(biases.len()));
        }
        let n = kinds.len();

        // Enabled links, validated.
        let mut seen: BTreeMap<(u32, u32), usize> = BTreeMap::new();
        let mut out_links: Vec<Vec<(u32, usize)>> = vec![Vec::new(); n];
        let mut enabled: Vec<(u32, u32, f32, usize)> = Vec::new();
        for (i, link) in desc.links.iter().enumerate() {
            let from = *index.get(&link.from).ok_or(NetError::DanglingLink {
                index: i,
                node: link.from,
            })?;
            let to = *index.get(&link.to).ok_or(NetError::DanglingLink {
                index: i,
                node: link.to,
            })?;
            if !link.weight.is_finite() {
                return Err(NetError::NonFiniteWeight {
                    index: i,
                    weight: link.weight,
                });
            }
            if matches!(kinds[to as usize], NeatNodeKind::Input | NeatNodeKind::Bias) {
                return Err(NetError::LinkIntoInput {
                    index: i,
                    node: link.to,
                });
            }
            if let Some(&first) = seen.get(&(link.from, link.to)) {
                return Err(NetError::DuplicateLink {
                    first,
                    second: i,
                    from: link.from,
                    to: link.to,
                });
            }
            seen.insert((link.from, link.to), i);
            if link.enabled {
                out_links[from as usize].push((to, enabled.len()));
                enabled.push((from, to, link.weight as f32, i));
            }
        }
        for list in &mut out_links {
            list.sort_unstable();
        }

        // Depth-first search classifying back edges (iterative: no recursion
        // limit on deep genomes).
        let mut back = vec![false; enabled.len()];
        let mut state = vec![0u8; n]; // 0 new, 1 on stack, 2 done
        let roots: Vec<u32> = inputs
            .iter()
            .chain(biases.iter())
            .copied()
            .chain(0..n as u32)
            .collect();
        for root in roots {
            if state[root as usize] != 0 {
                continue;
            }
            let mut stack: Vec<(u32, usize)> = vec![(root, 0)];
            state[root as usize] = 1;
            while let Some(&mut (node, ref mut next)) = stack.last_mut() {
                if let Some(&(to, link)) = out_links[node as usize].get(*next) {
                    *next += 1;
                    match state[to as usize] {
                        0 => {
                            state[to as usize] = 1;
                            stack.push((to, 0));
                        }
                        1 => back[link] = true,
                        _ => {}
                    }
                } else {
                    state[node as usize] = 2;
                    stack.pop();
                }
            }
        }

        // Kahn's algorithm over forward links, smallest index first.
        let mut indegree = vec![0usize; n];
        for (k, &(_, to, _, _)) in enabled.iter().enumerate() {
            if !back[k] {
                indegree[to as usize] += 1;
            }
        }
        let mut ready: BTreeSet<u32> = (0..n as u32)
            .filter(|&i| indegree[i as usize] == 0)
            .collect();
        let mut topo = Vec::with_capacity(n);
        while let Some(node) = ready.pop_first() {
            topo.push(node);
            for &(to, link) in &out_links[node as usize] {
                if !back[link] {
                    indegree[to as usize] -= 1;
                    if indegree[to as usize] == 0 {
                        ready.insert(to);
                    }
                }
            }
        }
        debug_assert_eq!(topo.len(), n, "forward links form a DAG");

        let mut incoming_of: Vec<Vec<(u32, f32)>> = vec![Vec::new(); n];
        for &(from, to, w, _) in &enabled {
            incoming_of[to as usize].push((from, w));
        }
        let order: Vec<u32> = topo
            .into_iter()
            .filter(|&i| {
                matches!(
                    kinds[i as usize],
                    NeatNodeKind::Hidden | NeatNodeKind::Output
                )
            })
            .collect();
        let mut incoming = Vec::with_capacity(order.len() + 1);
        let mut sources = Vec::new();
        let mut weights = Vec::new();
        incoming.push(0);
        for &node in &order {
            for &(from, w) in &incoming_of[node as usize] {
                sources.push(from);
                weights.push(w);
            }
            incoming.push(sources.len() as u32);
        }
        let hidden = kinds.iter().filter(|k| **k == NeatNodeKind::Hidden).count();
        Ok(NeatNetwork {
            inputs,
            bias: biases.first().copied(),
            outputs,
            order,
            incoming,
            sources,
            weights,
            values: vec![0.0; n],
            hidden,
        })
    }

    #[test]
    fn steepened_sigmoid_is_the_exact_sigmoid_within_its_bound() {
        let mut worst = 0.0f64;
        for i in -400_000..=400_000 {
            let z = i as f32 * 1e-5 * 4.0; // [-4, 4] in steps of 4e-5
            let exact = 1.0 / (1.0 + (-4.9 * f64::from(z)).exp());
            let got = f64::from(steepened_sigmoid(z));
            worst = worst.max((got - exact).abs());
            assert!((0.0..=1.0).contains(&got), "{z}: {got}");
        }
        assert!(worst < SIGMOID_MAX_ABS_ERROR, "worst error {worst}");
        assert_eq!(steepened_sigmoid(0.0), 0.5);
        assert_eq!(steepened_sigmoid(100.0), 1.0);
        assert_eq!(steepened_sigmoid(-100.0), 0.0);
    }

    fn node(id: u32, kind: NeatNodeKind) -> NeatNode {
        NeatNode { id, kind }
    }
    fn link(from: u32, to: u32, weight: f64) -> NeatLink {
        NeatLink {
            from,
            to,
            weight,
            enabled: true,
        }
    }
    fn sig(z: f32) -> f32 {
        steepened_sigmoid(z)
    }

    #[test]
    fn feedforward_chain_carries_this_steps_values() {
        // in(0) -> h(2) -> out(1): the output sees this step's input.
        let desc = NeatNetworkDesc {
            nodes: vec![
                node(0, NeatNodeKind::Input),
                node(1, NeatNodeKind::Output),
                node(2, NeatNodeKind::Hidden),
            ],
            links: vec![link(0, 2, 1.0), link(2, 1, 2.0)],
        };
        let mut net = NeatNetwork::from_desc(&desc, 1, 1, &NeatLimits::default()).unwrap();
        let mut out = [0.0];
        net.step(&[0.5], &mut out);
        assert_eq!(out[0], sig(2.0 * sig(0.5)));
    }

    #[test]
    fn recurrent_link_carries_previous_steps_value() {
        // in(0) -> h(2) -> out(1), and out(1) -> h(2) closes a cycle: h sees
        // the output of the previous step (0 at the first step).
        let desc = NeatNetworkDesc {
            nodes: vec![
                node(0, NeatNodeKind::Input),
                node(1, NeatNodeKind::Output),
                node(2, NeatNodeKind::Hidden),
            ],
            links: vec![link(0, 2, 1.0), link(2, 1, 1.0), link(1, 2, 3.0)],
        };
        let mut net = NeatNetwork::from_desc(&desc, 1, 1, &NeatLimits::default()).unwrap();
        let mut out = [0.0];
        net.step(&[1.0], &mut out);
        let h1 = sig(1.0);
        let o1 = sig(h1);
        assert_eq!(out[0], o1);
        net.step(&[1.0], &mut out);
        let h2 = sig(1.0 + 3.0 * o1);
        assert_eq!(out[0], sig(h2));
        net.reset();
        net.step(&[1.0], &mut out);
        assert_eq!(out[0], o1, "reset clears the recurrent state");
    }

    #[test]
    fn self_loop_carries_previous_value() {
        let desc = NeatNetworkDesc {
            nodes: vec![node(0, NeatNodeKind::Input), node(1, NeatNodeKind::Output)],
            links: vec![link(0, 1, 1.0), link(1, 1, -2.0)],
        };
        let mut net = NeatNetwork::from_desc(&desc, 1, 1, &NeatLimits::default()).unwrap();
        let mut out = [0.0];
        net.step(&[0.25], &mut out);
        let o1 = sig(0.25);
        assert_eq!(out[0], o1);
        net.step(&[0.25], &mut out);
        assert_eq!(out[0], sig(0.25 - 2.0 * o1));
    }

    #[test]
    fn bias_reads_one_and_disabled_links_are_ignored() {
        let desc = NeatNetworkDesc {
            nodes: vec![
                node(0, NeatNodeKind::Input),
                node(1, NeatNodeKind::Bias),
                node(2, NeatNodeKind::Output),
            ],
            links: vec![
                link(1, 2, 0.5),
                NeatLink {
                    from: 0,
                    to: 2,
                    weight: 100.0,
                    enabled: false,
                },
            ],
        };
        let mut net = NeatNetwork::from_desc(&desc, 1, 1, &NeatLimits::default()).unwrap();
        let mut out = [0.0];
        net.step(&[7.0], &mut out);
        assert_eq!(out[0], sig(0.5));
        assert_eq!(net.enabled_links(), 1);
    }

    /// A random description, mostly valid: ids shuffled and spread out,
    /// links among them (cycles, self-loops, disabled links), and with
    /// `flaw` one defect of each kind `from_desc` refuses (several of them
    /// at once sometimes, so that which one is reported first is tested).
    fn random_description(rng: &mut rand_chacha::ChaCha8Rng, flaw: u32) -> NeatNetworkDesc {
        use rand::Rng;
        let hidden = rng.random_range(0..40u32);
        let mut kinds: Vec<NeatNodeKind> = [NeatNodeKind::Input; 3]
            .into_iter()
            .chain([NeatNodeKind::Output; 2])
            .chain(std::iter::repeat_n(NeatNodeKind::Hidden, hidden as usize))
            .collect();
        if rng.random_bool(0.7) {
            kinds.push(NeatNodeKind::Bias);
        }
        // Small ids (looked up in a table) or large ones (searched).
        let base = if rng.random_bool(0.2) { 1 << 24 } else { 0 };
        let mut ids: Vec<u32> = (0..kinds.len() as u32)
            .map(|i| base + 3 * i + rng.random_range(0..3))
            .collect();
        for i in (1..ids.len()).rev() {
            ids.swap(i, rng.random_range(0..=i));
        }
        let mut nodes: Vec<NeatNode> = ids
            .iter()
            .zip(&kinds)
            .map(|(&id, &kind)| NeatNode { id, kind })
            .collect();
        let targets: Vec<u32> = nodes
            .iter()
            .filter(|n| matches!(n.kind, NeatNodeKind::Hidden | NeatNodeKind::Output))
            .map(|n| n.id)
            .collect();
        let mut links = Vec::new();
        let mut seen = BTreeSet::new();
        for _ in 0..rng.random_range(0..4 * (hidden as usize + 2)) {
            let from = ids[rng.random_range(0..ids.len())];
            let to = targets[rng.random_range(0..targets.len())];
            if seen.insert((from, to)) {
                links.push(NeatLink {
                    from,
                    to,
                    weight: rng.random_range(-3.0..3.0),
                    enabled: rng.random_bool(0.85),
                });
            }
        }
        for _ in 0..flaw {
            let at = rng.random_range(0..=links.len());
            let mut l = NeatLink {
                from: ids[rng.random_range(0..ids.len())],
                to: targets[rng.random_range(0..targets.len())],
                weight: 0.5,
                enabled: true,
            };
            match rng.random_range(0..6) {
                0 => l.to = 10_000 + rng.random_range(0..5),
                1 => l.from = 10_000,
                2 => {
                    l.weight = [f64::NAN, f64::INFINITY, f64::NEG_INFINITY][rng.random_range(0..3)]
                }
                3 => l.to = nodes[rng.random_range(0..3)].id,
                4 if !links.is_empty() => l = links[rng.random_range(0..links.len())],
                _ => {
                    let n = nodes[rng.random_range(0..nodes.len())];
                    let at = rng.random_range(0..=nodes.len());
                    nodes.insert(at, n);
                    continue;
                }
            }
            links.insert(at, l);
        }
        NeatNetworkDesc { nodes, links }
    }

    #[test]
    fn from_desc_agrees_with_the_map_based_reference_on_networks_and_errors() {
        use rand::SeedableRng;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let lim = NeatLimits::default();
        let (mut valid, mut refused) = (0, BTreeSet::new());
        for case in 0..3000 {
            let desc = random_description(&mut rng, [0, 0, 1, 2, 4][case % 5]);
            let inputs = if case % 97 == 0 { 2 } else { 3 };
            let got = NeatNetwork::from_desc(&desc, inputs, 2, &lim);
            let want = reference(&desc, inputs, 2, &lim);
            // Errors by their text (a NaN weight is not equal to itself).
            assert_eq!(
                got.as_ref().map_err(|e| format!("{e:?}")),
                want.as_ref().map_err(|e| format!("{e:?}")),
                "case {case}: {desc:?}"
            );
            match got {
                Ok(_) => valid += 1,
                Err(e) => {
                    refused.insert(
                        format!("{e:?}")
                            .split([' ', '(', '{'])
                            .next()
                            .unwrap_or_default()
                            .to_string(),
                    );
                }
            }
        }
        // Both outcomes, and every kind of refusal the generator makes.
        assert!(valid > 1000, "{valid} valid");
        assert_eq!(refused.len(), 6, "kinds of error seen: {refused:?}");
        // Networks too large for a bit per pair of nodes, with and without
        // a repeated link.
        let mut big = crate::controller::neat::random_desc(1100, 3, 5);
        assert!(big.nodes.len() > Joined::MAX_BITS_NODES);
        let got = NeatNetwork::from_desc(&big, 8, 2, &lim);
        assert!(got.is_ok());
        assert_eq!(got, reference(&big, 8, 2, &lim));
        let repeated = big.links[700];
        big.links.insert(2000, repeated);
        let got = NeatNetwork::from_desc(&big, 8, 2, &lim);
        assert!(matches!(
            got,
            Err(NetError::DuplicateLink {
                first: 700,
                second: 2000,
                ..
            })
        ));
        assert_eq!(got, reference(&big, 8, 2, &lim));
    }

    #[test]
    fn bad_descriptions_are_refused_by_name() {
        let base = || NeatNetworkDesc {
            nodes: vec![node(0, NeatNodeKind::Input), node(1, NeatNodeKind::Output)],
            links: vec![link(0, 1, 1.0)],
        };
        let lim = NeatLimits::default();
        let mut d = base();
        d.nodes.push(node(1, NeatNodeKind::Hidden));
        assert_eq!(
            NeatNetwork::from_desc(&d, 1, 1, &lim),
            Err(NetError::DuplicateNode(1))
        );
        let mut d = base();
        d.links.push(link(0, 9, 1.0));
        assert_eq!(
            NeatNetwork::from_desc(&d, 1, 1, &lim),
            Err(NetError::DanglingLink { index: 1, node: 9 })
        );
        let mut d = base();
        d.links[0].weight = f64::NAN;
        assert!(matches!(
            NeatNetwork::from_desc(&d, 1, 1, &lim),
            Err(NetError::NonFiniteWeight { index: 0, .. })
        ));
        let mut d = base();
        d.links.push(link(1, 0, 1.0));
        assert_eq!(
            NeatNetwork::from_desc(&d, 1, 1, &lim),
            Err(NetError::LinkIntoInput { index: 1, node: 0 })
        );
        let mut d = base();
        d.links.push(link(0, 1, 2.0));
        assert!(matches!(
            NeatNetwork::from_desc(&d, 1, 1, &lim),
            Err(NetError::DuplicateLink {
                first: 0,
                second: 1,
                ..
            })
        ));
        assert_eq!(
            NeatNetwork::from_desc(&base(), 2, 1, &lim),
            Err(NetError::WrongInputs {
                got: 1,
                expected: 2
            })
        );
        let small = NeatLimits {
            max_nodes: 1,
            max_links: 10,
        };
        assert_eq!(
            NeatNetwork::from_desc(&base(), 1, 1, &small),
            Err(NetError::TooManyNodes { got: 2, cap: 1 })
        );
    }

    #[test]
    fn inputs_and_outputs_follow_ascending_id() {
        // Inputs 5 and 3: input 0 is node 3. Outputs 9 and 7: output 0 is 7.
        let desc = NeatNetworkDesc {
            nodes: vec![
                node(5, NeatNodeKind::Input),
                node(3, NeatNodeKind::Input),
                node(9, NeatNodeKind::Output),
                node(7, NeatNodeKind::Output),
            ],
            links: vec![link(3, 7, 1.0), link(5, 9, -1.0)],
        };
        let mut net = NeatNetwork::from_desc(&desc, 2, 2, &NeatLimits::default()).unwrap();
        let mut out = [0.0; 2];
        net.step(&[0.2, 0.9], &mut out);
        assert_eq!(out, [sig(0.2), sig(-0.9)]);
    }
}
