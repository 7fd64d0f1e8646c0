//! The `tolman.v1.Evaluator` implementation: decode and validate through
//! `proto::convert`, evaluate on the CPU pool, encode the reply.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;

use common::GenomeEval;
use proto::convert::{check_peer, EvalRequest, ExperimentRef, Limits, WorkerInfo};
use proto::wire;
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
    /// experiments and twice as many sets of prepared epochs (a run's
    /// current generation's and the next one's, prepared ahead).
    pub fn new(info: WorkerInfo, pool: CpuPool, cache_capacity: usize) -> Self {
        Self {
            inner: Arc::new(Inner {
                info,
                pool,
                cache: ExperimentCache::new(cache_capacity),
                prepared: PreparedCache::new(2 * cache_capacity),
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

/// Everything a request needs, done on the CPU pool. Once the batch is
/// evaluated, if no other batch is in flight (the worker would go idle
/// while the master runs its optimiser), its `next_epochs` are queued for
/// preparation on the pool, to be ready when the next generation's first
/// batch comes.
fn handle(inner: &Arc<Inner>, req: wire::EvaluateRequest) -> Result<Vec<GenomeEval>, Status> {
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
    let hash = req.experiment.hash();
    let prepared = if req.epochs.is_empty() {
        Err(common::EvalError::NoEpochs)
    } else {
        inner.prepared.get_or_prepare(hash, &exp, &req.epochs)
    };
    let next = Arc::new(req.next_epochs);
    // The next epochs are prepared as soon as a pool thread has nothing
    // left of this batch (see `evaluate_prepared_parallel_then`), or else
    // once it is evaluated: queued once, by whichever comes first.
    let queued = std::sync::atomic::AtomicBool::new(false);
    let prefetch = || {
        let alone = inner.in_flight.load(Ordering::SeqCst) == 1;
        if alone && !next.is_empty() && !queued.swap(true, Ordering::SeqCst) {
            let (ahead, exp, next) = (inner.clone(), exp.clone(), next.clone());
            inner.pool.spawn(move || {
                if ahead.prepared.prefetch(hash, &exp, &next) {
                    tracing::trace!("prepared the next epochs ahead");
                }
            });
        }
    };
    let evals = prepared.and_then(|p| {
        common::eval::evaluate_prepared_parallel_then(&exp, &p, &req.genomes, &prefetch)
    });
    if evals.is_ok() {
        prefetch();
    }
    evals.map_err(|e| {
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

#[cfg(test)]
mod tests {
    use super::*;
    use common::Experiment;
    use proto::convert::{encode_request, ExperimentHash};
    use wire::evaluator_server::Evaluator as _;

    fn service(threads: usize) -> EvaluatorService {
        let info = WorkerInfo {
            protocol_version: proto::PROTOCOL_VERSION,
            fingerprint: proto::FINGERPRINT.to_string(),
            cores: threads as u32,
            limits: Limits::default(),
            worker_id: "test".into(),
        };
        EvaluatorService::new(info, CpuPool::new(threads).expect("pool"), 2)
    }

    fn small() -> (Experiment, Vec<common::Genome>) {
        let mut spec = common::ExperimentSpec::default();
        spec.epoch.steps = 20;
        spec.epoch.epochs = 2;
        let exp = Experiment::new(spec, 4).expect("experiment");
        let n = exp.spec().controller.genome_len().expect("dense");
        (exp, vec![common::Genome::Dense(vec![0.01; n])])
    }

    /// Wait until the pool has run everything queued before this call.
    async fn drain(s: &EvaluatorService) {
        s.inner.pool.run(|| ()).await.expect("pool alive");
    }

    #[tokio::test]
    async fn an_answered_batch_alone_prepares_its_next_epochs_ahead() {
        let s = service(1);
        let (exp, genomes) = small();
        let hash = ExperimentHash::of(&exp);
        let now = common::epoch::epochs(exp.spec(), 4, "train", 0, 2);
        let next = common::epoch::epochs(exp.spec(), 4, "train", 1, 2);
        let mut req = encode_request(&exp, hash, true, &now, &genomes, 0, 0);
        req.next_epochs = next.iter().map(Into::into).collect();
        let reply = s.evaluate(Request::new(req)).await.expect("answered");
        assert_eq!(reply.into_inner().results.len(), 1);
        drain(&s).await;
        // Held already: a prefetch of them now has nothing to do.
        assert!(!s.inner.prepared.prefetch(hash, &exp, &next));
        // While epochs never hinted at are not held.
        let later = common::epoch::epochs(exp.spec(), 4, "train", 2, 2);
        assert!(s.inner.prepared.prefetch(hash, &exp, &later));
    }

    #[tokio::test]
    async fn a_batch_with_another_in_flight_leaves_the_hint() {
        let s = service(1);
        let (exp, genomes) = small();
        let hash = ExperimentHash::of(&exp);
        let now = common::epoch::epochs(exp.spec(), 4, "train", 0, 2);
        let next = common::epoch::epochs(exp.spec(), 4, "train", 1, 2);
        let mut req = encode_request(&exp, hash, true, &now, &genomes, 0, 0);
        req.next_epochs = next.iter().map(Into::into).collect();
        let _other = InFlight::new(&s.inner.in_flight);
        s.evaluate(Request::new(req)).await.expect("answered");
        drain(&s).await;
        assert!(s.inner.prepared.prefetch(hash, &exp, &next), "not prepared");
    }

    #[tokio::test]
    async fn a_bad_hint_is_refused_by_name() {
        let s = service(1);
        let (exp, genomes) = small();
        let hash = ExperimentHash::of(&exp);
        let now = common::epoch::epochs(exp.spec(), 4, "train", 0, 2);
        let mut req = encode_request(&exp, hash, true, &now, &genomes, 0, 0);
        let mut bad: Vec<wire::Epoch> = now.iter().map(Into::into).collect();
        bad[1].d_prime = f64::NAN;
        req.next_epochs = bad;
        let status = s
            .evaluate(Request::new(req.clone()))
            .await
            .expect_err("refused");
        assert_eq!(status.code(), tonic::Code::InvalidArgument);
        assert!(
            status.message().contains("next_epochs[1].d_prime"),
            "{}",
            status.message()
        );
        req.next_epochs = vec![wire::Epoch::from(&now[0]); 1025];
        let status = s.evaluate(Request::new(req)).await.expect_err("refused");
        assert_eq!(status.code(), tonic::Code::InvalidArgument);
        assert!(
            status.message().starts_with("next_epochs"),
            "{}",
            status.message()
        );
    }
}
