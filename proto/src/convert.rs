//! Wire <-> domain conversions, validating once. Everything that crosses the
//! network goes through here; handlers on either side see only domain types.
//!
//! [`EvalRequest::from_wire`] checks everything a request says on its own
//! (sizes, finiteness, kinds, the experiment if carried). A request may name
//! its experiment by hash, so the genomes' fit to the experiment
//! (dimensions, NEAT references and caps) is checked where their
//! controllers are built, by `common::eval::evaluate_prepared`, whose errors
//! name the genome.

use std::fmt;

use common::controller::{esn::Reservoir, ControllerContext};
use common::experiment::{Experiment, ExperimentParts};
use common::spec::ExperimentSpec;
use common::NeatNodeKind;
use common::{EpochDesc, EpochOutcome, Genome, GenomeEval, NeatLink, NeatNetworkDesc, NeatNode};
use sha2::{Digest, Sha256};

use crate::wire;

/// A wire value that cannot become a domain value: which field, and why.
/// Displays as `field: reason`, e.g. `genomes[3].dense.values[17]: not finite (NaN)`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{field}: {reason}")]
pub struct ConvertError {
    /// The field's path in the message, e.g. `epochs[2].d`.
    pub field: String,
    /// What is wrong with it.
    pub reason: String,
}

impl ConvertError {
    /// An error about `field`.
    pub fn new(field: impl Into<String>, reason: impl Into<String>) -> Self {
        Self {
            field: field.into(),
            reason: reason.into(),
        }
    }

    /// The same error under a parent field (`genomes[3]` + `dense` ->
    /// `genomes[3].dense`).
    pub fn under(mut self, parent: &str) -> Self {
        self.field = if self.field.is_empty() {
            parent.to_string()
        } else if self.field.starts_with('[') {
            format!("{parent}{}", self.field)
        } else {
            format!("{parent}.{}", self.field)
        };
        self
    }
}

fn finite(field: impl FnOnce() -> String, v: f64) -> Result<f64, ConvertError> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(ConvertError::new(field(), format!("not finite ({v})")))
    }
}

/// What a worker accepts in one request (also sent in the handshake).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Limits {
    /// Largest encoded request, bytes.
    pub max_request_bytes: u64,
    /// Most genomes per request.
    pub max_genomes: u32,
    /// Most epochs per request.
    pub max_epochs: u32,
}

impl Default for Limits {
    /// 32 MiB, 4096 genomes, 1024 epochs: a generation of the paper's
    /// experiments is a few hundred kilobytes and 16 epochs.
    fn default() -> Self {
        Self {
            max_request_bytes: 32 << 20,
            max_genomes: 4096,
            max_epochs: 1024,
        }
    }
}

impl From<Limits> for wire::Limits {
    fn from(l: Limits) -> Self {
        Self {
            max_request_bytes: l.max_request_bytes,
            max_genomes: l.max_genomes,
            max_epochs: l.max_epochs,
        }
    }
}

impl TryFrom<wire::Limits> for Limits {
    type Error = ConvertError;
    fn try_from(l: wire::Limits) -> Result<Self, ConvertError> {
        if l.max_genomes == 0 {
            return Err(ConvertError::new(
                "limits.max_genomes",
                "must be at least 1",
            ));
        }
        if l.max_epochs == 0 {
            return Err(ConvertError::new("limits.max_epochs", "must be at least 1"));
        }
        if l.max_request_bytes < 1024 {
            return Err(ConvertError::new(
                "limits.max_request_bytes",
                format!("{} is below the minimum of 1024", l.max_request_bytes),
            ));
        }
        Ok(Self {
            max_request_bytes: l.max_request_bytes,
            max_genomes: l.max_genomes,
            max_epochs: l.max_epochs,
        })
    }
}

// ---------------------------------------------------------------- handshake

/// A peer whose protocol version or fingerprint differs from ours.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum Mismatch {
    /// Different protocol versions; names both.
    #[error("protocol version mismatch: {local_role} speaks v{local}, {peer_role} speaks v{peer}")]
    Version {
        local_role: &'static str,
        local: u32,
        peer_role: &'static str,
        peer: u32,
    },
    /// Different builds/simulators; names both.
    #[error("build fingerprint mismatch: {local_role} is {local}, {peer_role} is {peer} (rebuild both from the same source)")]
    Fingerprint {
        local_role: &'static str,
        local: String,
        peer_role: &'static str,
        peer: String,
    },
}

/// Check a peer's `(version, fingerprint)` against ours.
/// `local_role`/`peer_role` are "master" or "worker", for the message.
pub fn check_peer(
    local_role: &'static str,
    local: (u32, &str),
    peer_role: &'static str,
    peer: (u32, &str),
) -> Result<(), Mismatch> {
    if local.0 != peer.0 {
        return Err(Mismatch::Version {
            local_role,
            local: local.0,
            peer_role,
            peer: peer.0,
        });
    }
    if local.1 != peer.1 {
        return Err(Mismatch::Fingerprint {
            local_role,
            local: local.1.to_string(),
            peer_role,
            peer: peer.1.to_string(),
        });
    }
    Ok(())
}

/// What a worker tells a master in the handshake.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct WorkerInfo {
    /// The worker's protocol version.
    pub protocol_version: u32,
    /// The worker's build fingerprint.
    pub fingerprint: String,
    /// Threads of its evaluation pool (at least 1).
    pub cores: u32,
    /// What it accepts.
    pub limits: Limits,
    /// A name for logs.
    pub worker_id: String,
}

impl From<&WorkerInfo> for wire::HelloReply {
    fn from(w: &WorkerInfo) -> Self {
        Self {
            protocol_version: w.protocol_version,
            fingerprint: w.fingerprint.clone(),
            cores: w.cores,
            limits: Some(w.limits.into()),
            worker_id: w.worker_id.clone(),
        }
    }
}

impl TryFrom<wire::HelloReply> for WorkerInfo {
    type Error = ConvertError;
    fn try_from(r: wire::HelloReply) -> Result<Self, ConvertError> {
        if r.cores == 0 {
            return Err(ConvertError::new("cores", "must be at least 1"));
        }
        let limits = r
            .limits
            .ok_or_else(|| ConvertError::new("limits", "missing"))?
            .try_into()?;
        Ok(Self {
            protocol_version: r.protocol_version,
            fingerprint: r.fingerprint,
            cores: r.cores,
            limits,
            worker_id: r.worker_id,
        })
    }
}

// --------------------------------------------------------------- experiment

/// SHA-256 of an experiment's canonical encoding: the compact serde_json
/// bytes of `{"spec": .., "context": ..}` ([`ExperimentParts`]).
#[derive(Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct ExperimentHash(pub [u8; 32]);

impl ExperimentHash {
    /// The hash of `exp`.
    pub fn of(exp: &Experiment) -> Self {
        // Serialising plain data structs to a Vec cannot fail; an empty
        // encoding would still hash consistently on both sides.
        let bytes = serde_json::to_vec(exp).unwrap_or_default();
        Self(Sha256::digest(&bytes).into())
    }
}

impl fmt::Display for ExperimentHash {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for b in &self.0 {
            write!(f, "{b:02x}")?;
        }
        Ok(())
    }
}

impl fmt::Debug for ExperimentHash {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "ExperimentHash({self})")
    }
}

impl TryFrom<&[u8]> for ExperimentHash {
    type Error = ConvertError;
    fn try_from(b: &[u8]) -> Result<Self, ConvertError> {
        let arr: [u8; 32] = b.try_into().map_err(|_| {
            ConvertError::new(
                "experiment_hash",
                format!("must be 32 bytes (SHA-256), got {}", b.len()),
            )
        })?;
        Ok(Self(arr))
    }
}

impl From<&Experiment> for wire::Experiment {
    fn from(exp: &Experiment) -> Self {
        let reservoir = match exp.context() {
            ControllerContext::None => None,
            ControllerContext::Esn(r) => Some(wire::Reservoir {
                n: u32::try_from(r.n).unwrap_or(u32::MAX),
                w_row: r.w.iter().map(|e| e.0).collect(),
                w_col: r.w.iter().map(|e| e.1).collect(),
                w_value: r.w.iter().map(|e| e.2).collect(),
                w_in: r.w_in.clone(),
            }),
        };
        Self {
            spec_json: serde_json::to_vec(exp.spec()).unwrap_or_default(),
            reservoir,
        }
    }
}

impl TryFrom<wire::Reservoir> for Reservoir {
    type Error = ConvertError;
    fn try_from(r: wire::Reservoir) -> Result<Self, ConvertError> {
        let len = r.w_row.len();
        if r.w_col.len() != len || r.w_value.len() != len {
            return Err(ConvertError::new(
                "w_row",
                format!(
                    "w_row, w_col and w_value must have equal lengths, got {}, {} and {}",
                    len,
                    r.w_col.len(),
                    r.w_value.len()
                ),
            ));
        }
        let mut w = Vec::with_capacity(len);
        for (k, ((&i, &j), &v)) in r.w_row.iter().zip(&r.w_col).zip(&r.w_value).enumerate() {
            if i >= r.n {
                return Err(ConvertError::new(
                    format!("w_row[{k}]"),
                    format!("{i} is out of range for n = {}", r.n),
                ));
            }
            if j >= r.n {
                return Err(ConvertError::new(
                    format!("w_col[{k}]"),
                    format!("{j} is out of range for n = {}", r.n),
                ));
            }
            w.push((i, j, finite(|| format!("w_value[{k}]"), v)?));
        }
        for (k, &v) in r.w_in.iter().enumerate() {
            finite(|| format!("w_in[{k}]"), v)?;
        }
        Ok(Reservoir {
            n: r.n as usize,
            w,
            w_in: r.w_in,
        })
    }
}

impl TryFrom<wire::Experiment> for Experiment {
    type Error = ConvertError;
    /// Decode and validate (`Experiment::from_parts`: the spec's ranges, the
    /// reservoir's shape and its match with the spec).
    fn try_from(e: wire::Experiment) -> Result<Self, ConvertError> {
        let spec: ExperimentSpec = serde_json::from_slice(&e.spec_json).map_err(|err| {
            ConvertError::new("spec_json", format!("not a valid experiment spec: {err}"))
        })?;
        let context = match e.reservoir {
            None => ControllerContext::None,
            Some(r) => {
                ControllerContext::Esn(Reservoir::try_from(r).map_err(|e| e.under("reservoir"))?)
            }
        };
        let parts = ExperimentParts { spec, context };
        Experiment::from_parts(parts.spec, parts.context)
            .map_err(|err| ConvertError::new("", format!("invalid experiment: {err}")))
    }
}

/// A decoded experiment and its hash (computed here, never trusted).
#[derive(Debug, Clone)]
pub struct DecodedExperiment {
    /// The validated experiment.
    pub experiment: Experiment,
    /// Its canonical hash.
    pub hash: ExperimentHash,
}

// ------------------------------------------------------------------ epochs

impl From<&EpochDesc> for wire::Epoch {
    fn from(e: &EpochDesc) -> Self {
        Self {
            d: e.d,
            d_prime: e.d_prime,
            seed: e.seed,
        }
    }
}

/// Decode epoch `index` (the index goes into the error's field).
pub fn epoch_from_wire(index: usize, e: &wire::Epoch) -> Result<EpochDesc, ConvertError> {
    epoch_from_wire_in("epochs", index, e)
}

/// Decode element `index` of the epoch list `list` (`epochs` or
/// `next_epochs`: the error's field is `list[index].field`).
fn epoch_from_wire_in(
    list: &str,
    index: usize,
    e: &wire::Epoch,
) -> Result<EpochDesc, ConvertError> {
    let desc = EpochDesc {
        d: e.d,
        d_prime: e.d_prime,
        seed: e.seed,
    };
    if let Err(err) = desc.validate(index) {
        let field = match &err {
            common::epoch::EpochError::Invalid { field, .. } => format!("{list}[{index}].{field}"),
            _ => format!("{list}[{index}]"),
        };
        return Err(ConvertError::new(field, err.to_string()));
    }
    Ok(desc)
}

// ----------------------------------------------------------------- genomes

fn kind_to_wire(k: NeatNodeKind) -> wire::NeatNodeKind {
    match k {
        NeatNodeKind::Input => wire::NeatNodeKind::Input,
        NeatNodeKind::Bias => wire::NeatNodeKind::Bias,
        NeatNodeKind::Hidden => wire::NeatNodeKind::Hidden,
        NeatNodeKind::Output => wire::NeatNodeKind::Output,
    }
}

impl From<&Genome> for wire::Genome {
    fn from(g: &Genome) -> Self {
        let kind = match g {
            Genome::Dense(v) => wire::genome::Kind::Dense(wire::DenseGenome { values: v.clone() }),
            Genome::Neat(n) => wire::genome::Kind::Neat(wire::NeatGenome {
                nodes: n
                    .nodes
                    .iter()
                    .map(|node| wire::NeatNode {
                        id: node.id,
                        kind: kind_to_wire(node.kind) as i32,
                    })
                    .collect(),
                links: n
                    .links
                    .iter()
                    .map(|l| wire::NeatLink {
                        from: l.from,
                        to: l.to,
                        weight: l.weight,
                        enabled: l.enabled,
                    })
                    .collect(),
            }),
        };
        Self { kind: Some(kind) }
    }
}

impl TryFrom<wire::Genome> for Genome {
    type Error = ConvertError;
    /// Structural checks only (kind present, values finite, node kinds
    /// known); dimensions and NEAT references are checked against the
    /// experiment when the controller is built.
    fn try_from(g: wire::Genome) -> Result<Self, ConvertError> {
        match g.kind {
            None => Err(ConvertError::new("kind", "missing (set `dense` or `neat`)")),
            Some(wire::genome::Kind::Dense(d)) => {
                if d.values.is_empty() {
                    return Err(ConvertError::new("dense.values", "empty"));
                }
                for (j, &v) in d.values.iter().enumerate() {
                    finite(|| format!("dense.values[{j}]"), v)?;
                }
                Ok(Genome::Dense(d.values))
            }
            Some(wire::genome::Kind::Neat(n)) => {
                let mut nodes = Vec::with_capacity(n.nodes.len());
                for (j, node) in n.nodes.iter().enumerate() {
                    let kind = match wire::NeatNodeKind::try_from(node.kind) {
                        Ok(wire::NeatNodeKind::Input) => NeatNodeKind::Input,
                        Ok(wire::NeatNodeKind::Bias) => NeatNodeKind::Bias,
                        Ok(wire::NeatNodeKind::Hidden) => NeatNodeKind::Hidden,
                        Ok(wire::NeatNodeKind::Output) => NeatNodeKind::Output,
                        Ok(wire::NeatNodeKind::Unspecified) | Err(_) => {
                            return Err(ConvertError::new(
                                format!("neat.nodes[{j}].kind"),
                                format!(
                                    "{} is not a node kind (1 input, 2 bias, 3 hidden, 4 output)",
                                    node.kind
                                ),
                            ))
                        }
                    };
                    nodes.push(NeatNode { id: node.id, kind });
                }
                let mut links = Vec::with_capacity(n.links.len());
                for (j, l) in n.links.iter().enumerate() {
                    let weight = finite(|| format!("neat.links[{j}].weight"), l.weight)?;
                    links.push(NeatLink {
                        from: l.from,
                        to: l.to,
                        weight,
                        enabled: l.enabled,
                    });
                }
                Ok(Genome::Neat(NeatNetworkDesc { nodes, links }))
            }
        }
    }
}

// ------------------------------------------------------------------ request

/// How a request names its experiment.
#[derive(Debug, Clone)]
pub enum ExperimentRef {
    /// Only the hash: the worker must already hold it.
    Hash(ExperimentHash),
    /// Carried (and its hash checked against the request's).
    Full(Box<DecodedExperiment>),
}

impl ExperimentRef {
    /// The experiment's hash.
    pub fn hash(&self) -> ExperimentHash {
        match self {
            ExperimentRef::Hash(h) => *h,
            ExperimentRef::Full(d) => d.hash,
        }
    }
}

/// A validated `EvaluateRequest`.
#[derive(Debug, Clone)]
pub struct EvalRequest {
    /// The sender's protocol version (not yet compared).
    pub protocol_version: u32,
    /// The sender's fingerprint (not yet compared).
    pub fingerprint: String,
    /// The experiment, by hash or carried.
    pub experiment: ExperimentRef,
    /// At least one, at most `limits.max_epochs`.
    pub epochs: Vec<EpochDesc>,
    /// At least one, at most `limits.max_genomes`, structurally valid.
    pub genomes: Vec<Genome>,
    /// For logs.
    pub generation: u64,
    /// For logs.
    pub batch_id: u64,
    /// The epochs of the master's next batch, to prepare once this one is
    /// answered (a hint; at most `limits.max_epochs`; may be empty).
    pub next_epochs: Vec<EpochDesc>,
}

impl EvalRequest {
    /// Decode and validate a request on its own terms (everything except
    /// the genomes' fit to the experiment: see the module docs).
    pub fn from_wire(r: wire::EvaluateRequest, limits: &Limits) -> Result<Self, ConvertError> {
        let hash = ExperimentHash::try_from(r.experiment_hash.as_slice())?;
        let experiment = match r.experiment {
            None => ExperimentRef::Hash(hash),
            Some(e) => {
                let experiment = Experiment::try_from(e).map_err(|e| e.under("experiment"))?;
                let actual = ExperimentHash::of(&experiment);
                if actual != hash {
                    return Err(ConvertError::new(
                        "experiment_hash",
                        format!(
                            "{hash} does not match the carried experiment, whose hash is {actual}"
                        ),
                    ));
                }
                ExperimentRef::Full(Box::new(DecodedExperiment { experiment, hash }))
            }
        };
        if r.epochs.is_empty() {
            return Err(ConvertError::new(
                "epochs",
                "empty: a batch needs at least one epoch",
            ));
        }
        if r.epochs.len() > limits.max_epochs as usize {
            return Err(ConvertError::new(
                "epochs",
                format!(
                    "{} epochs, over the cap of {}",
                    r.epochs.len(),
                    limits.max_epochs
                ),
            ));
        }
        if r.genomes.is_empty() {
            return Err(ConvertError::new(
                "genomes",
                "empty: a batch needs at least one genome",
            ));
        }
        if r.genomes.len() > limits.max_genomes as usize {
            return Err(ConvertError::new(
                "genomes",
                format!(
                    "{} genomes, over the cap of {}",
                    r.genomes.len(),
                    limits.max_genomes
                ),
            ));
        }
        if r.next_epochs.len() > limits.max_epochs as usize {
            return Err(ConvertError::new(
                "next_epochs",
                format!(
                    "{} epochs, over the cap of {}",
                    r.next_epochs.len(),
                    limits.max_epochs
                ),
            ));
        }
        let epochs = r
            .epochs
            .iter()
            .enumerate()
            .map(|(k, e)| epoch_from_wire(k, e))
            .collect::<Result<Vec<_>, _>>()?;
        let next_epochs = r
            .next_epochs
            .iter()
            .enumerate()
            .map(|(k, e)| epoch_from_wire_in("next_epochs", k, e))
            .collect::<Result<Vec<_>, _>>()?;
        let genomes = r
            .genomes
            .into_iter()
            .enumerate()
            .map(|(i, g)| Genome::try_from(g).map_err(|e| e.under(&format!("genomes[{i}]"))))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self {
            protocol_version: r.protocol_version,
            fingerprint: r.fingerprint,
            experiment,
            epochs,
            genomes,
            generation: r.generation,
            batch_id: r.batch_id,
            next_epochs,
        })
    }
}

/// Build a wire request (the master side). `with_experiment` carries the
/// experiment; otherwise only its hash goes. `next_epochs` is left empty
/// (the farm sets it when it knows the next generation's epochs).
pub fn encode_request(
    experiment: &Experiment,
    hash: ExperimentHash,
    with_experiment: bool,
    epochs: &[EpochDesc],
    genomes: &[Genome],
    generation: u64,
    batch_id: u64,
) -> wire::EvaluateRequest {
    wire::EvaluateRequest {
        protocol_version: crate::PROTOCOL_VERSION,
        fingerprint: crate::FINGERPRINT.to_string(),
        experiment_hash: hash.0.to_vec(),
        experiment: with_experiment.then(|| experiment.into()),
        epochs: epochs.iter().map(Into::into).collect(),
        genomes: genomes.iter().map(Into::into).collect(),
        generation,
        batch_id,
        next_epochs: Vec::new(),
    }
}

// -------------------------------------------------------------------- reply

impl From<&EpochOutcome> for wire::EpochOutcome {
    fn from(o: &EpochOutcome) -> Self {
        Self {
            min_d2_target: o.min_d2_target,
            min_d2_entry: o.min_d2_entry,
            mean_d2_target: o.mean_d2_target,
            reached_at: o.reached_at,
            stayed: o.stayed,
            direct: o.direct,
            collided_at: o.collided_at,
        }
    }
}

impl From<&[GenomeEval]> for wire::EvaluateReply {
    fn from(evals: &[GenomeEval]) -> Self {
        Self {
            results: evals
                .iter()
                .map(|e| wire::GenomeResult {
                    fitness: e.fitness,
                    outcomes: e.outcomes.iter().map(Into::into).collect(),
                })
                .collect(),
        }
    }
}

/// Decode a worker's reply to a request of `n_genomes` genomes on
/// `n_epochs` epochs, checking the counts and that every number is finite
/// (the master side: a worker that answers garbage is caught here).
pub fn decode_reply(
    reply: wire::EvaluateReply,
    n_genomes: usize,
    n_epochs: usize,
) -> Result<Vec<GenomeEval>, ConvertError> {
    if reply.results.len() != n_genomes {
        return Err(ConvertError::new(
            "results",
            format!("{} results for {} genomes", reply.results.len(), n_genomes),
        ));
    }
    reply
        .results
        .into_iter()
        .enumerate()
        .map(|(i, r)| {
            if r.outcomes.len() != n_epochs {
                return Err(ConvertError::new(
                    format!("results[{i}].outcomes"),
                    format!("{} outcomes for {} epochs", r.outcomes.len(), n_epochs),
                ));
            }
            let fitness = finite(|| format!("results[{i}].fitness"), r.fitness)?;
            let outcomes = r
                .outcomes
                .iter()
                .enumerate()
                .map(|(k, o)| {
                    let f = |name: &str| format!("results[{i}].outcomes[{k}].{name}");
                    Ok(EpochOutcome {
                        min_d2_target: finite(|| f("min_d2_target"), o.min_d2_target)?,
                        min_d2_entry: finite(|| f("min_d2_entry"), o.min_d2_entry)?,
                        mean_d2_target: finite(|| f("mean_d2_target"), o.mean_d2_target)?,
                        reached_at: o.reached_at,
                        stayed: o.stayed,
                        direct: o.direct,
                        collided_at: o.collided_at,
                    })
                })
                .collect::<Result<Vec<_>, ConvertError>>()?;
            Ok(GenomeEval { outcomes, fitness })
        })
        .collect()
}
