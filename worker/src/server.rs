//! The server: a listener and a shutdown future in, a running gRPC server
//! out (mini-redis style, so tests bind port 0 and stop it at will).

use std::future::Future;
use std::time::Duration;

/// After shutdown and the last in-flight request, how long replies get to
/// flush before remaining (idle) connections are closed.
const SHUTDOWN_GRACE: Duration = Duration::from_millis(500);

use proto::convert::{Limits, WorkerInfo};
use proto::wire::evaluator_server::EvaluatorServer;
use tokio::net::TcpListener;
use tonic::service::interceptor::InterceptedService;
use tonic::transport::{Server, ServerTlsConfig};

use crate::auth::TokenCheck;
use crate::pool::CpuPool;
use crate::service::EvaluatorService;

/// How a worker serves.
#[derive(Debug, Clone)]
pub struct WorkerConfig {
    /// Evaluation threads (default: the available cores).
    pub threads: usize,
    /// Bearer token required on every evaluator and reflection call.
    pub token: Option<String>,
    /// Request caps (also announced in the handshake).
    pub limits: Limits,
    /// Decoded experiments kept by hash (default 32; twice as many sets of
    /// prepared epochs).
    pub cache_capacity: usize,
    /// The protocol version announced and required (default
    /// [`proto::PROTOCOL_VERSION`]; tests change it to provoke a mismatch).
    pub protocol_version: u32,
    /// The fingerprint announced and required (default [`proto::FINGERPRINT`]).
    pub fingerprint: String,
}

impl Default for WorkerConfig {
    fn default() -> Self {
        Self {
            threads: std::thread::available_parallelism().map_or(1, |n| n.get()),
            token: None,
            limits: Limits::default(),
            cache_capacity: 32,
            protocol_version: proto::PROTOCOL_VERSION,
            fingerprint: proto::FINGERPRINT.to_string(),
        }
    }
}

/// Why the worker could not start or stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum WorkerError {
    /// Binding or reading the listener failed.
    #[error("i/o: {0}")]
    Io(#[from] std::io::Error),
    /// The CPU pool could not be built.
    #[error("cannot build the evaluation pool: {0}")]
    Pool(#[from] rayon::ThreadPoolBuildError),
    /// The gRPC transport failed (TLS configuration, serving).
    #[error("transport: {0}")]
    Transport(#[from] tonic::transport::Error),
    /// Reflection could not be built from the descriptor set.
    #[error("reflection: {0}")]
    Reflection(#[from] tonic_reflection::server::Error),
    /// A configuration that cannot work (names the flag).
    #[error("{0}")]
    Config(String),
}

/// Serve `tolman.v1.Evaluator`, `grpc.health.v1.Health` and reflection on
/// `listener` until `shutdown` completes.
///
/// Shutdown: health turns NOT_SERVING for every service, new connections
/// are refused, in-flight requests finish and are answered, then this
/// returns `Ok(())`.
pub async fn serve(
    listener: TcpListener,
    config: WorkerConfig,
    tls: Option<ServerTlsConfig>,
    shutdown: impl Future<Output = ()> + Send,
) -> Result<(), WorkerError> {
    let pool = CpuPool::new(config.threads)?;
    let worker_id = format!(
        "{}:{}",
        std::env::var("HOSTNAME").unwrap_or_else(|_| "worker".into()),
        std::process::id()
    );
    let info = WorkerInfo {
        protocol_version: config.protocol_version,
        fingerprint: config.fingerprint.clone(),
        cores: u32::try_from(pool.threads()).unwrap_or(u32::MAX),
        limits: config.limits,
        worker_id,
    };
    let service = EvaluatorService::new(info, pool, config.cache_capacity);
    let in_flight = service.in_flight();
    let max = usize::try_from(config.limits.max_request_bytes).unwrap_or(usize::MAX);
    let auth = TokenCheck::new(config.token.as_deref());
    let evaluator = InterceptedService::new(
        EvaluatorServer::new(service)
            .max_decoding_message_size(max)
            .max_encoding_message_size(max),
        auth.clone(),
    );

    let (reporter, health) = tonic_health::server::health_reporter();
    reporter
        .set_serving::<EvaluatorServer<EvaluatorService>>()
        .await;
    let reflection = tonic_reflection::server::Builder::configure()
        .register_encoded_file_descriptor_set(proto::FILE_DESCRIPTOR_SET)
        .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
        .build_v1()?;
    let reflection = InterceptedService::new(reflection, auth);

    let mut builder = Server::builder();
    if let Some(tls) = tls {
        builder = builder.tls_config(tls)?;
    }
    let local = listener.local_addr()?;
    tracing::info!(%local, threads = config.threads, "worker serving");
    // Without TCP_NODELAY, small replies wait for delayed ACKs (~40 ms).
    let incoming = tokio_stream::StreamExt::map(
        tokio_stream::wrappers::TcpListenerStream::new(listener),
        |conn| {
            conn.inspect(|s| {
                let _ = s.set_nodelay(true);
            })
        },
    );
    let reporter_for_shutdown = reporter.clone();
    let (fired_tx, fired_rx) = tokio::sync::oneshot::channel::<()>();
    let signal = async move {
        shutdown.await;
        tracing::info!("shutting down: health NOT_SERVING, finishing in-flight work");
        reporter_for_shutdown
            .set_not_serving::<EvaluatorServer<EvaluatorService>>()
            .await;
        reporter_for_shutdown
            .set_service_status("", tonic_health::ServingStatus::NotServing)
            .await;
        let _ = fired_tx.send(());
    };
    let server = builder
        .add_service(health)
        .add_service(reflection)
        .add_service(evaluator)
        .serve_with_incoming_shutdown(incoming, signal);
    // Graceful shutdown waits for clients to close their connections; an
    // idle client that never does must not keep the worker alive. Once the
    // signal has fired and no request is in flight, allow a short grace for
    // the last replies to flush, then stop.
    let drained = async move {
        if fired_rx.await.is_err() {
            std::future::pending::<()>().await;
        }
        while in_flight.load(std::sync::atomic::Ordering::SeqCst) > 0 {
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        tokio::time::sleep(SHUTDOWN_GRACE).await;
    };
    tokio::select! {
        r = server => r?,
        () = drained => tracing::info!("in-flight work done; closing remaining connections"),
    }
    tracing::info!("worker stopped");
    Ok(())
}
