//! The `tolman.v1.Evaluator` implementation: decode and validate through
//! `proto::convert`, evaluate on the CPU pool, encode the reply.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;

use common::{Experiment, GenomeEval};
use proto::convert::{check_peer, EvalRequest, ExperimentRef, Limits, WorkerInfo};
use proto::wire;
use rayon::prelude::*;
use tonic::{Request, Response, Status};

use crate::cache::{ExperimentCache, PreparedCache};
use crate::pool::CpuPool;

/// The evaluator service's state, shared by all connections.
#[derive(Debug, Clone)]
pub struct EvaluatorService {
    inner: Arc<Inner>,
}

#[derive(Debug)]
struct Inner {
    info: WorkerInfo,
    pool: CpuPool,
    cache: ExperimentCache,
    prepared: PreparedCache,
    in_flight: Arc<AtomicUsize>,
}

/// Counts a request as in flight while alive.
struct InFlight(Arc<AtomicUsize>);

impl InFlight {
    fn new(counter: &Arc<AtomicUsize>) -> Self {
        counter.fetch_add(1, Ordering::SeqCst);
        Self(counter.clone())
    }
}

impl Drop for InFlight {
    fn drop(&mut self) {
        self.0.fetch_sub(1, Ordering::SeqCst);
    }
}

impl EvaluatorService {
    /// A service that answers with `info` (its version, fingerprint, cores
    /// and limits), evaluates on `pool` and caches up to `cache_capacity`
    /// experiments.
    pub fn new(info: WorkerInfo, pool: CpuPool, cache_capacity: usize) -> Self {
        Self {
            inner: Arc::new(Inner {
                info,
                pool,
                cache: ExperimentCache::new(cache_capacity),
                prepared: PreparedCache::new(4),
                in_flight: Arc::new(AtomicUsize::new(0)),
            }),
        }
    }

    /// Requests being evaluated now (read by the shutdown protocol).
    pub fn in_flight(&self) -> Arc<AtomicUsize> {
        self.inner.in_flight.clone()
    }

    /// What the handshake reports.
    pub fn info(&self) -> &WorkerInfo {
        &self.inner.info
    }
}

/// Evaluate `genomes` of a batch in parallel on the current rayon pool,
/// results in genome order, on epochs prepared once (for every batch of
/// the generation: see [`PreparedCache`]); a genome's result depends only
/// on itself.
fn evaluate_parallel(
    exp: &Experiment,
    prepared: &[common::PreparedEpoch],
    genomes: &[common::Genome],
) -> Result<Vec<GenomeEval>, common::EvalError> {
    let chunk = common::eval::parallel_chunk(genomes.len(), rayon::current_num_threads());
    let per_genome: Vec<Result<Vec<GenomeEval>, common::EvalError>> = genomes
        .par_chunks(chunk)
        .with_max_len(1)
        .enumerate()
        .map(|(c, gs)| {
            common::eval::evaluate_prepared(exp, prepared, gs).map_err(|e| match e {
                common::EvalError::Genome { index, source } => common::EvalError::Genome {
                    index: c * chunk + index,
                    source,
                },
                other => other,
            })
        })
        .collect();
    let mut out = Vec::with_capacity(genomes.len());
    for r in per_genome {
        out.extend(r?);
    }
    Ok(out)
}

/// Everything a request needs, done on the CPU pool.
fn handle(inner: &Inner, req: wire::EvaluateRequest) -> Result<Vec<GenomeEval>, Status> {
    let limits: &Limits = &inner.info.limits;
    let req =
        EvalRequest::from_wire(req, limits).map_err(|e| Status::invalid_argument(e.to_string()))?;
    check_peer(
        "worker",
        (inner.info.protocol_version, &inner.info.fingerprint),
        "master",
        (req.protocol_version, &req.fingerprint),
    )
    .map_err(|e| Status::failed_precondition(e.to_string()))?;
    let exp = match &req.experiment {
        ExperimentRef::Full(decoded) => {
            inner.cache.insert(decoded.hash, decoded.experiment.clone())
        }
        ExperimentRef::Hash(h) => inner.cache.get(h).ok_or_else(|| {
            Status::failed_precondition(format!(
                "unknown experiment {h}: resend the request with `experiment` set"
            ))
        })?,
    };
    // The genomes' fit to the experiment is checked where the evaluation
    // builds their controllers (in parallel); an invalid genome is reported
    // named `genomes[i]`, before any result is sent.
    let prepared = if req.epochs.is_empty() {
        Err(common::EvalError::NoEpochs)
    } else {
        inner
            .prepared
            .get_or_prepare(req.experiment.hash(), &exp, &req.epochs)
    };
    prepared
        .and_then(|p| evaluate_parallel(&exp, &p, &req.genomes))
        .map_err(|e| {
            let field = match &e {
                common::EvalError::Genome { index, .. } => format!("genomes[{index}]"),
                common::EvalError::Epoch(_) | common::EvalError::NoEpochs => "epochs".to_string(),
            };
            Status::invalid_argument(format!("{field}: {e}"))
        })
}

#[tonic::async_trait]
impl wire::evaluator_server::Evaluator for EvaluatorService {
    async fn hello(
        &self,
        request: Request<wire::HelloRequest>,
    ) -> Result<Response<wire::HelloReply>, Status> {
        let hello = request.into_inner();
        let info = &self.inner.info;
        check_peer(
            "worker",
            (info.protocol_version, &info.fingerprint),
            "master",
            (hello.protocol_version, &hello.fingerprint),
        )
        .map_err(|e| {
            tracing::warn!(client = %hello.client, "refused handshake: {e}");
            Status::failed_precondition(e.to_string())
        })?;
        tracing::info!(client = %hello.client, "handshake accepted");
        Ok(Response::new(info.into()))
    }

    async fn evaluate(
        &self,
        request: Request<wire::EvaluateRequest>,
    ) -> Result<Response<wire::EvaluateReply>, Status> {
        let _counted = InFlight::new(&self.inner.in_flight);
        let req = request.into_inner();
        let span = tracing::debug_span!(
            "batch",
            generation = req.generation,
            batch = req.batch_id,
            genomes = req.genomes.len()
        );
        let inner = self.inner.clone();
        let result = self
            .inner
            .pool
            .run(move || handle(&inner, req))
            .await
            .map_err(|p| Status::internal(p.to_string()))?;
        let _enter = span.enter();
        match result {
            Ok(evals) => {
                tracing::debug!("evaluated");
                Ok(Response::new(wire::EvaluateReply::from(evals.as_slice())))
            }
            Err(status) => {
                tracing::debug!(code = ?status.code(), "rejected: {}", status.message());
                Err(status)
            }
        }
    }
}
