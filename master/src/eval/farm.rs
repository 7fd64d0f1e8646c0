//! The gRPC farm: schedules a job's genomes in batches onto workers.
//!
//! Scheduling, per job (one generation):
//! - Workers are `host:port` names; a name resolving to several addresses
//!   counts as several workers. Names are re-resolved every
//!   [`FarmConfig::resolve_every`]. One channel per worker address.
//! - A worker is admitted after a handshake (`Hello`: same protocol version
//!   and fingerprint). A worker that fails is retried with exponential
//!   backoff ([`FarmConfig::backoff_min`] .. [`FarmConfig::backoff_max`])
//!   and re-admitted once its handshake succeeds again.
//! - Batches are cut when a worker has room (at most
//!   [`FarmConfig::max_in_flight`] requests each), sized from its measured
//!   throughput: at most [`FarmConfig::target_batch`] of its compute, and
//!   (guided self-scheduling) at most half its share, by cores, of the
//!   genomes not yet sent, so that batches shrink towards the end of a job
//!   and the workers finish together; at least [`FarmConfig::min_batch`]
//!   of compute (and one genome per core) unless that is more than its
//!   share.
//! - A small job (the whole of it at most [`FarmConfig::small_job`] of the
//!   ready workers' measured throughput together, as CMA-ES's generations
//!   of about 20 genomes are) is cut by the workers' speeds instead: each
//!   worker's share of the job, less what it already holds, in one
//!   request: one request per worker per generation instead of guided
//!   self-scheduling's three or four, each costing the master and the
//!   worker about 160 µs of CPU apiece against about 10 ms of compute per
//!   worker in such a generation. (A second, pipelined request gains
//!   nothing here: the generation's barrier waits for the last answer
//!   anyway, and a worker's threads share one request's genomes.)
//! - The farm's network I/O runs on the calling thread (a current-thread
//!   runtime driven while a job runs): no hand-over between threads on the
//!   path of a request or an answer, and no thread of the master competing
//!   with local workers for cores.
//! - Every request has a deadline: `deadline_factor` times its expected
//!   time, at least `min_deadline`. A failed or timed-out batch goes back to
//!   the front of the queue and on to another worker.
//! - At the tail, a worker with nothing in flight duplicates the oldest
//!   outstanding batch (once per batch); the first answer wins; a second
//!   answer must be bit-identical or the farm fails loudly
//!   ([`EvalError::Nondeterministic`]). Copies that answer after their job
//!   ended are compared at the next job.
//! - Results are reassembled in genome order.
//! - If no worker can serve for [`FarmConfig::worker_wait`], the job fails
//!   with [`EvalError::NoWorkers`] naming every worker's last error.

use std::collections::{HashMap, VecDeque};
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

use common::{Experiment, GenomeEval};
use proto::convert::{check_peer, decode_reply, encode_request, ExperimentHash, WorkerInfo};
use proto::wire;
use proto::wire::evaluator_client::EvaluatorClient;
use tokio::sync::mpsc;
use tonic::metadata::{Ascii, MetadataValue};
use tonic::service::interceptor::InterceptedService;
use tonic::transport::{Certificate, Channel, ClientTlsConfig, Endpoint, Identity};
use tracing::Instrument;

use super::tls_check::TlsCheck;
use super::{bitwise_difference, EvalError, EvalJob, Evaluator, WorkerStats};

/// Added to twice a batch's expected time before it counts as a straggler.
const STRAGGLER_MARGIN: Duration = Duration::from_millis(20);

/// How the farm finds, talks to and schedules workers.
#[derive(Debug, Clone)]
pub struct FarmConfig {
    /// Worker names, `host:port` each (a name may resolve to several
    /// addresses: each is a worker).
    pub workers: Vec<String>,
    /// How long the farm waits with no worker able to serve before the job
    /// fails (default 60 s).
    pub worker_wait: Duration,
    /// Bearer token sent to workers.
    pub token: Option<String>,
    /// CA certificate (PEM) to verify workers' TLS certificates; enables TLS.
    pub tls_ca: Option<PathBuf>,
    /// Client certificate (PEM) for mutual TLS (with `tls_key`).
    pub tls_cert: Option<PathBuf>,
    /// Client key (PEM) for mutual TLS (with `tls_cert`).
    pub tls_key: Option<PathBuf>,
    /// Name to verify in the workers' certificates (default: each worker's
    /// host name as configured).
    pub tls_domain: Option<String>,
    /// Longest compute time a batch should take on its worker (default
    /// 100 ms; the aim is 50-200 ms for the bulk of a large job).
    pub target_batch: Duration,
    /// Shortest compute time of a batch, from the worker's measured rate
    /// (default 3 ms; the last batches of a job are this small).
    pub min_batch: Duration,
    /// Requests in flight per worker (default 2).
    pub max_in_flight: usize,
    /// A job that the ready workers together need at most this long for
    /// (from their measured rates) is split among them by speed, in one
    /// request each, instead of by guided self-scheduling (default 40 ms;
    /// zero turns it off).
    pub small_job: Duration,
    /// Shortest request deadline (default 10 s).
    pub min_deadline: Duration,
    /// A request's deadline is this many times its expected time (default 10).
    pub deadline_factor: f64,
    /// Timeout of a connection attempt and of a handshake (default 2 s).
    pub connect_timeout: Duration,
    /// First retry delay after a worker fails (default 250 ms).
    pub backoff_min: Duration,
    /// Longest retry delay (default 5 s).
    pub backoff_max: Duration,
    /// How often names are re-resolved (default 10 s).
    pub resolve_every: Duration,
    /// Attempts a batch may be rejected (INVALID_ARGUMENT and the like)
    /// before the job fails (default 3).
    pub max_rejections: u32,
    /// Largest message sent or received, bytes (default 64 MiB; workers cap
    /// requests themselves).
    pub max_message_bytes: usize,
}

impl Default for FarmConfig {
    fn default() -> Self {
        Self {
            workers: Vec::new(),
            worker_wait: Duration::from_secs(60),
            token: None,
            tls_ca: None,
            tls_cert: None,
            tls_key: None,
            tls_domain: None,
            target_batch: Duration::from_millis(100),
            min_batch: Duration::from_millis(3),
            max_in_flight: 2,
            small_job: Duration::from_millis(40),
            min_deadline: Duration::from_secs(10),
            deadline_factor: 10.0,
            connect_timeout: Duration::from_secs(2),
            backoff_min: Duration::from_millis(250),
            backoff_max: Duration::from_secs(5),
            resolve_every: Duration::from_secs(10),
            max_rejections: 3,
            max_message_bytes: 64 << 20,
        }
    }
}

impl FarmConfig {
    fn validate(&self) -> Result<(), EvalError> {
        let bad = |m: String| Err(EvalError::Config(m));
        if self.workers.is_empty() {
            return bad("--workers: give at least one host:port".into());
        }
        for w in &self.workers {
            match w.rsplit_once(':') {
                Some((host, port)) if !host.is_empty() && port.parse::<u16>().is_ok() => {}
                _ => {
                    return bad(format!(
                        "--workers: `{w}` is not host:port (e.g. node1:50051)"
                    ))
                }
            }
        }
        if self.max_in_flight == 0 {
            return bad("max_in_flight must be at least 1".into());
        }
        if !(self.deadline_factor.is_finite() && self.deadline_factor >= 1.0) {
            return bad(format!(
                "deadline_factor {} must be at least 1",
                self.deadline_factor
            ));
        }
        if self.tls_cert.is_some() != self.tls_key.is_some() {
            return bad("--tls-cert and --tls-key go together".into());
        }
        if self.tls_cert.is_some() && self.tls_ca.is_none() {
            return bad(
                "--tls-cert needs --tls-ca (the CA that signed the workers' certificates)".into(),
            );
        }
        if let Some(t) = &self.token {
            if t.is_empty() || MetadataValue::<Ascii>::try_from(format!("Bearer {t}")).is_err() {
                return bad("--token-file: the token must be non-empty printable ASCII".into());
            }
        }
        Ok(())
    }
}

/// Adds `authorization: Bearer <token>` to every call.
#[derive(Debug, Clone)]
struct Bearer(Option<MetadataValue<Ascii>>);

impl tonic::service::Interceptor for Bearer {
    fn call(&mut self, mut req: tonic::Request<()>) -> Result<tonic::Request<()>, tonic::Status> {
        if let Some(v) = &self.0 {
            req.metadata_mut().insert("authorization", v.clone());
        }
        Ok(req)
    }
}

type Client = EvaluatorClient<InterceptedService<Channel, Bearer>>;

#[derive(Debug, Clone, PartialEq)]
enum State {
    /// Not yet handshaken (or to be probed now).
    Probe,
    /// A probe is running.
    Probing,
    /// Admitted.
    Ready,
    /// Failed; probed again at `until`.
    Backoff { until: Instant },
    /// No longer among the resolved addresses.
    Gone,
}

#[derive(Debug)]
struct Slot {
    name: String,
    addr: SocketAddr,
    /// The name its TLS certificate must carry.
    domain: String,
    client: Client,
    state: State,
    failures_in_row: u32,
    info: Option<WorkerInfo>,
    knows: Option<ExperimentHash>,
    /// Genome evaluations per second of the whole worker (smoothed).
    rate: Option<f64>,
    in_flight: usize,
    /// Since when the worker has held work (`None`: nothing in flight), up
    /// to the last answer already booked.
    busy_mark: Option<Instant>,
    /// Busy time and genomes answered over it (decaying), for `rate`.
    busy_secs: f64,
    busy_genomes: f64,
    last_error: String,
    stats: WorkerStats,
    latency_sum: Duration,
}

impl Slot {
    fn label(&self) -> String {
        if self.name.starts_with(&self.addr.to_string()) {
            self.name.clone()
        } else {
            format!("{} ({})", self.name, self.addr)
        }
    }

    fn state_name(&self) -> String {
        match &self.state {
            State::Ready => "ready".into(),
            State::Probe | State::Probing if self.info.is_none() && self.last_error.is_empty() => {
                "connecting".into()
            }
            State::Gone => "gone".into(),
            _ => format!("unavailable: {}", self.last_error),
        }
    }
}

/// Why one attempt failed, as the scheduler sees it.
#[derive(Debug)]
enum Failure {
    /// The worker does not hold the experiment: resend with it.
    UnknownExperiment,
    /// The worker refused the request as invalid (counts towards
    /// `max_rejections`).
    Rejected(String),
    /// Transport error, timeout, overload, garbage reply: try elsewhere.
    Worker(String),
}

#[derive(Debug)]
struct AttemptDone {
    attempt: u64,
    slot: usize,
    result: Result<Vec<GenomeEval>, Failure>,
}

#[derive(Debug)]
struct ProbeDone {
    slot: usize,
    result: Result<WorkerInfo, String>,
}

#[derive(Debug, Clone)]
struct Attempt {
    job: u64,
    batch: usize,
    slot: usize,
    started: Instant,
    with_experiment: bool,
}

#[derive(Debug, Clone)]
struct Batch {
    start: usize,
    end: usize,
    done_by: Option<usize>,
    copies: usize,
    failed_before: bool,
    rejections: u32,
    duplicated: bool,
}

/// Results of the last finished job, kept to check late duplicate answers.
#[derive(Debug)]
struct Finished {
    job: u64,
    generation: u64,
    batches: Vec<Batch>,
    results: Vec<GenomeEval>,
}

/// The gRPC cluster as an [`Evaluator`]. It owns a small tokio runtime for
/// network I/O and blocks on it per job.
#[derive(Debug)]
pub struct Farm {
    rt: tokio::runtime::Runtime,
    config: FarmConfig,
    tls: Option<ClientTlsConfig>,
    /// Explains refused TLS handshakes (the same certificates as `tls`).
    tls_check: Option<TlsCheck>,
    bearer: Bearer,
    slots: Vec<Slot>,
    last_resolve: Option<Instant>,
    attempts: HashMap<u64, Attempt>,
    next_attempt: u64,
    next_job: u64,
    done_tx: mpsc::UnboundedSender<AttemptDone>,
    done_rx: mpsc::UnboundedReceiver<AttemptDone>,
    probe_tx: mpsc::UnboundedSender<ProbeDone>,
    probe_rx: mpsc::UnboundedReceiver<ProbeDone>,
    finished: Option<Finished>,
    /// The experiment hashes computed so far (by pointer of the Arc).
    hashes: Vec<(Arc<Experiment>, ExperimentHash)>,
}

impl Farm {
    /// Validate `config`, resolve the workers and start handshaking with
    /// them. Does not wait for workers: a job waits (up to `worker_wait`).
    pub fn connect(config: FarmConfig) -> Result<Farm, EvalError> {
        config.validate()?;
        let tls = match &config.tls_ca {
            None => None,
            Some(ca) => {
                let read = |p: &PathBuf, flag: &str| {
                    std::fs::read(p)
                        .map_err(|e| EvalError::Config(format!("--{flag} {}: {e}", p.display())))
                };
                let mut tls = ClientTlsConfig::new()
                    .ca_certificate(Certificate::from_pem(read(ca, "tls-ca")?));
                if let (Some(c), Some(k)) = (&config.tls_cert, &config.tls_key) {
                    tls = tls.identity(Identity::from_pem(
                        read(c, "tls-cert")?,
                        read(k, "tls-key")?,
                    ));
                }
                Some(tls)
            }
        };
        let tls_check = match &config.tls_ca {
            None => None,
            Some(ca) => Some(TlsCheck::new(
                ca,
                config.tls_cert.as_deref().zip(config.tls_key.as_deref()),
            )?),
        };
        let bearer = Bearer(
            config
                .token
                .as_ref()
                .and_then(|t| MetadataValue::try_from(format!("Bearer {t}")).ok()),
        );
        // Driven by the caller's thread in `block_on` (see the module doc).
        let rt = tokio::runtime::Builder::new_current_thread()
            .thread_name("farm-io")
            .enable_all()
            .build()
            .map_err(|e| EvalError::Start(format!("tokio runtime: {e}")))?;
        let (done_tx, done_rx) = mpsc::unbounded_channel();
        let (probe_tx, probe_rx) = mpsc::unbounded_channel();
        let mut farm = Farm {
            rt,
            config,
            tls,
            tls_check,
            bearer,
            slots: Vec::new(),
            last_resolve: None,
            attempts: HashMap::new(),
            next_attempt: 0,
            next_job: 0,
            done_tx,
            done_rx,
            probe_tx,
            probe_rx,
            finished: None,
            hashes: Vec::new(),
        };
        farm.resolve()?;
        farm.start_probes();
        Ok(farm)
    }

    /// Resolve every name; add new addresses, mark vanished ones gone.
    fn resolve(&mut self) -> Result<(), EvalError> {
        self.last_resolve = Some(Instant::now());
        let names = self.config.workers.clone();
        for name in names {
            let found: Result<Vec<SocketAddr>, _> = self
                .rt
                .block_on(async {
                    tokio::time::timeout(
                        Duration::from_secs(2),
                        tokio::net::lookup_host(name.as_str()),
                    )
                    .await
                })
                .map_err(|_| "timed out".to_string())
                .and_then(|r| r.map(|it| it.collect()).map_err(|e| e.to_string()));
            let mut addrs = match found {
                Ok(a) => a,
                Err(e) => {
                    tracing::warn!(worker = %name, "cannot resolve: {e}");
                    continue;
                }
            };
            addrs.sort();
            addrs.dedup();
            for slot in self.slots.iter_mut().filter(|s| s.name == name) {
                if !addrs.contains(&slot.addr) && slot.state != State::Gone {
                    tracing::info!(worker = %slot.label(), "no longer resolved: gone");
                    slot.state = State::Gone;
                } else if addrs.contains(&slot.addr) && slot.state == State::Gone {
                    slot.state = State::Probe;
                }
            }
            for addr in addrs {
                if !self.slots.iter().any(|s| s.name == name && s.addr == addr) {
                    let slot = self.new_slot(&name, addr)?;
                    tracing::info!(worker = %slot.label(), "new worker address");
                    self.slots.push(slot);
                }
            }
        }
        Ok(())
    }

    fn new_slot(&self, name: &str, addr: SocketAddr) -> Result<Slot, EvalError> {
        let host = name.rsplit_once(':').map_or(name, |(h, _)| h);
        let host = host
            .strip_prefix('[')
            .and_then(|h| h.strip_suffix(']'))
            .unwrap_or(host);
        let domain = self
            .config
            .tls_domain
            .clone()
            .unwrap_or_else(|| host.to_string());
        let scheme = if self.tls.is_some() { "https" } else { "http" };
        let mut endpoint = Endpoint::from_shared(format!("{scheme}://{addr}"))
            .map_err(|e| EvalError::Config(format!("worker {name}: {e}")))?
            .connect_timeout(self.config.connect_timeout)
            .tcp_nodelay(true)
            .http2_keep_alive_interval(Duration::from_secs(10))
            .keep_alive_timeout(Duration::from_secs(20));
        if let Some(tls) = &self.tls {
            endpoint = endpoint
                .tls_config(tls.clone().domain_name(domain.clone()))
                .map_err(|e| EvalError::Config(format!("worker {name}: TLS: {e}")))?;
        }
        // Entering the runtime: a lazy channel spawns its connection task.
        let _guard = self.rt.enter();
        let channel = endpoint.connect_lazy();
        let client = EvaluatorClient::with_interceptor(channel, self.bearer.clone())
            .max_decoding_message_size(self.config.max_message_bytes)
            .max_encoding_message_size(self.config.max_message_bytes);
        let label = if name.starts_with(&addr.to_string()) {
            name.to_string()
        } else {
            format!("{name} ({addr})")
        };
        Ok(Slot {
            name: name.to_string(),
            addr,
            domain,
            client,
            state: State::Probe,
            failures_in_row: 0,
            info: None,
            knows: None,
            rate: None,
            in_flight: 0,
            busy_mark: None,
            busy_secs: 0.0,
            busy_genomes: 0.0,
            last_error: String::new(),
            stats: WorkerStats {
                worker: label,
                ..Default::default()
            },
            latency_sum: Duration::ZERO,
        })
    }

    /// Start a handshake with every worker due for one.
    fn start_probes(&mut self) {
        let now = Instant::now();
        for (i, slot) in self.slots.iter_mut().enumerate() {
            let due = match slot.state {
                State::Probe => true,
                State::Backoff { until } => now >= until && slot.in_flight == 0,
                _ => false,
            };
            if !due {
                continue;
            }
            slot.state = State::Probing;
            let mut client = slot.client.clone();
            let tx = self.probe_tx.clone();
            let timeout = self.config.connect_timeout;
            let label = slot.label();
            let tls_check = self.tls_check.clone();
            let (addr, domain) = (slot.addr, slot.domain.clone());
            self.rt.spawn(async move {
                let hello = wire::HelloRequest {
                    protocol_version: proto::PROTOCOL_VERSION,
                    fingerprint: proto::FINGERPRINT.to_string(),
                    client: format!("master pid {}", std::process::id()),
                };
                let mut req = tonic::Request::new(hello);
                req.set_timeout(timeout);
                let result = match tokio::time::timeout(timeout, client.hello(req)).await {
                    Err(_) => Err(format!("handshake timed out after {timeout:?}")),
                    Ok(Err(status)) => {
                        let mut text = status_text(&status);
                        if is_transport(&status) {
                            match &tls_check {
                                Some(check) => {
                                    if let Some(why) = check.diagnose(addr, &domain, timeout).await
                                    {
                                        text = format!("{text} ({why})");
                                    }
                                }
                                // The connection was made, then broken: a
                                // plaintext master talking to a TLS worker
                                // ends so (an HTTP/2 protocol error or a
                                // broken pipe, as it happens).
                                None if !text.contains("tcp connect error") => {
                                    text.push_str(
                                        " (if the worker uses TLS, give --tls-ca, the CA that signed its certificate)",
                                    );
                                }
                                None => {}
                            }
                        }
                        Err(text)
                    }
                    Ok(Ok(reply)) => match WorkerInfo::try_from(reply.into_inner()) {
                        Err(e) => Err(format!("bad handshake reply: {e}")),
                        Ok(info) => check_peer(
                            "master",
                            (proto::PROTOCOL_VERSION, proto::FINGERPRINT),
                            "worker",
                            (info.protocol_version, &info.fingerprint),
                        )
                        .map(|()| info)
                        .map_err(|e| e.to_string()),
                    },
                };
                if let Err(e) = &result {
                    tracing::debug!(worker = %label, "handshake failed: {e}");
                }
                let _ = tx.send(ProbeDone { slot: i, result });
            });
        }
    }

    fn on_probe(&mut self, p: ProbeDone) {
        let backoff = self.backoff_for(p.slot);
        let slot = &mut self.slots[p.slot];
        if slot.state != State::Probing {
            return;
        }
        match p.result {
            Ok(info) => {
                tracing::info!(worker = %slot.label(), cores = info.cores, id = %info.worker_id, "worker admitted");
                if slot.info.as_ref().map(|i| &i.worker_id) != Some(&info.worker_id) {
                    // A new process: it holds nothing.
                    slot.knows = None;
                }
                slot.info = Some(info);
                slot.state = State::Ready;
                slot.failures_in_row = 0;
                slot.last_error.clear();
            }
            Err(e) => {
                slot.last_error = e;
                slot.failures_in_row = slot.failures_in_row.saturating_add(1);
                slot.state = State::Backoff {
                    until: Instant::now() + backoff,
                };
            }
        }
    }

    fn backoff_for(&self, slot: usize) -> Duration {
        let k = self.slots[slot].failures_in_row.min(16);
        let d = self.config.backoff_min.saturating_mul(1u32 << k);
        d.min(self.config.backoff_max)
    }

    fn fail_slot(&mut self, slot: usize, error: String) {
        let backoff = self.backoff_for(slot);
        let s = &mut self.slots[slot];
        s.stats.failures += 1;
        tracing::warn!(worker = %s.label(), "request failed: {error}; retrying in {backoff:?}");
        s.last_error = error;
        s.failures_in_row = s.failures_in_row.saturating_add(1);
        if s.state == State::Ready {
            s.state = State::Backoff {
                until: Instant::now() + backoff,
            };
        }
    }

    fn hash_of(&mut self, exp: &Arc<Experiment>) -> ExperimentHash {
        if let Some((_, h)) = self.hashes.iter().find(|(e, _)| Arc::ptr_eq(e, exp)) {
            return *h;
        }
        let h = ExperimentHash::of(exp);
        self.hashes.push((exp.clone(), h));
        if self.hashes.len() > 4 {
            self.hashes.remove(0);
        }
        h
    }

    /// Genomes of job `job_id` (cut into `batches`) that `slot` holds in
    /// flight.
    fn held_by(&self, slot: usize, job_id: u64, batches: &[Batch]) -> usize {
        self.attempts
            .values()
            .filter(|a| a.slot == slot && a.job == job_id)
            .map(|a| batches[a.batch].end - batches[a.batch].start)
            .sum()
    }

    /// Genomes per batch for `slot` when `remaining` of job `job_id`'s
    /// `job_len` genomes are not yet sent (the rest cut into `batches`,
    /// some held by workers in flight). A small job (see
    /// [`FarmConfig::small_job`]): the slot's share by speed of `remaining`
    /// and everything held, less what it holds, in one request. Otherwise:
    /// at most `target_batch` of its compute and at most half its share (by
    /// cores, among ready workers) of `remaining`; at least `min_batch` of
    /// its compute and one genome per core, but never more than its share.
    fn batch_size(
        &self,
        slot: usize,
        remaining: usize,
        job_len: usize,
        job_id: u64,
        batches: &[Batch],
    ) -> usize {
        let cores_of = |s: &Slot| s.info.as_ref().map_or(1, |i| i.cores as usize).max(1);
        let ready_cores: usize = self
            .slots
            .iter()
            .filter(|s| s.state == State::Ready)
            .map(cores_of)
            .sum();
        let s = &self.slots[slot];
        let cores = cores_of(s);
        // This worker's share by cores of what is left, and half of it.
        let share = (remaining * cores).div_ceil(ready_cores.max(cores));
        let guided = share.div_ceil(2);
        let cap = s
            .info
            .as_ref()
            .map_or(usize::MAX, |i| i.limits.max_genomes as usize)
            .max(1);
        // A small job, every ready worker's speed known: split by speed.
        let speeds: Option<f64> = self
            .slots
            .iter()
            .filter(|s| s.state == State::Ready)
            .map(|s| s.rate.filter(|r| *r > 0.0))
            .sum();
        if let (Some(total), Some(rate)) = (speeds, s.rate.filter(|r| *r > 0.0)) {
            if job_len as f64 / total <= self.config.small_job.as_secs_f64() {
                let held_by_ready: usize = (0..self.slots.len())
                    .filter(|&i| self.slots[i].state == State::Ready)
                    .map(|i| self.held_by(i, job_id, batches))
                    .sum();
                let by_speed = ((remaining + held_by_ready) as f64 * rate / total).ceil() as usize;
                let to_send = by_speed.saturating_sub(self.held_by(slot, job_id, batches));
                return to_send.clamp(1, cap).min(remaining);
            }
        }
        let n = match s.rate {
            // Unknown speed: one genome per core, a quick measurement.
            None => cores,
            Some(rate) => {
                let most = (rate * self.config.target_batch.as_secs_f64()).round() as usize;
                let least = (rate * self.config.min_batch.as_secs_f64()).round() as usize;
                // The floor never exceeds the share: a fast worker must not
                // take a small job whole while others wait.
                guided.min(most).max(least.min(share)).max(cores.min(share))
            }
        };
        n.clamp(1, cap).min(remaining)
    }

    fn deadline_for(&self, slot: usize, genomes: usize) -> Duration {
        let s = &self.slots[slot];
        let expected = match s.rate {
            Some(rate) if rate > 0.0 => Duration::from_secs_f64(
                (genomes as f64 / rate
                    * self.config.deadline_factor
                    * self.config.max_in_flight as f64)
                    .min(86_400.0),
            ),
            _ => Duration::ZERO,
        };
        expected.max(self.config.min_deadline)
    }

    /// Send batch `b` of the current job to `slot`.
    #[allow(clippy::too_many_arguments)]
    fn dispatch(
        &mut self,
        job_id: u64,
        job: &EvalJob,
        hash: ExperimentHash,
        batches: &mut [Batch],
        b: usize,
        slot: usize,
        duplicate: bool,
    ) {
        let (start, end) = (batches[b].start, batches[b].end);
        batches[b].copies += 1;
        let with_experiment = self.slots[slot].knows != Some(hash);
        let attempt_id = self.next_attempt;
        self.next_attempt += 1;
        let mut req = encode_request(
            &job.experiment,
            hash,
            with_experiment,
            &job.epochs,
            &job.genomes[start..end],
            job.generation,
            attempt_id,
        );
        // Every batch carries the hint; a worker acts on it when it has no
        // other batch in flight (it would otherwise go idle).
        if let Some(next) = &job.next_epochs {
            req.next_epochs = next.iter().map(Into::into).collect();
        }
        let deadline = self.deadline_for(slot, end - start);
        let s = &mut self.slots[slot];
        if s.in_flight == 0 {
            s.busy_mark = Some(Instant::now());
        }
        s.in_flight += 1;
        if duplicate {
            s.stats.duplicates += 1;
        } else if batches[b].failed_before {
            s.stats.retries += 1;
        }
        self.attempts.insert(
            attempt_id,
            Attempt {
                job: job_id,
                batch: b,
                slot,
                started: Instant::now(),
                with_experiment,
            },
        );
        let mut client = s.client.clone();
        let tx = self.done_tx.clone();
        let n_genomes = end - start;
        let n_epochs = job.epochs.len();
        let span = tracing::debug_span!(
            "batch",
            generation = job.generation,
            attempt = attempt_id,
            worker = %s.stats.worker,
            genomes = n_genomes,
            first = start,
            duplicate
        );
        self.rt.spawn(
            async move {
                let mut request = tonic::Request::new(req);
                request.set_timeout(deadline);
                let result = match tokio::time::timeout(deadline, client.evaluate(request)).await {
                    Err(_) => Err(Failure::Worker(format!("deadline of {deadline:?} passed"))),
                    Ok(Err(status)) => Err(classify(&status)),
                    Ok(Ok(reply)) => decode_reply(reply.into_inner(), n_genomes, n_epochs)
                        .map_err(|e| Failure::Worker(format!("bad reply: {e}"))),
                };
                tracing::debug!(ok = result.is_ok(), "batch done");
                let _ = tx.send(AttemptDone {
                    attempt: attempt_id,
                    slot,
                    result,
                });
            }
            .instrument(span),
        );
    }

    /// Book an answered attempt's latency and throughput on its slot.
    fn account(&mut self, a: &Attempt, slot: usize, genomes: usize) {
        let now = Instant::now();
        let s = &mut self.slots[slot];
        let latency = now - a.started;
        s.stats.batches += 1;
        s.stats.evaluations += genomes as u64;
        s.latency_sum += latency;
        s.stats.mean_latency = s.latency_sum / u32::try_from(s.stats.batches).unwrap_or(u32::MAX);
        // Throughput over the time the worker held work (whatever the number
        // in flight and their sizes), the older half forgotten every second.
        let since = s.busy_mark.unwrap_or(a.started);
        s.busy_secs += (now - since).as_secs_f64();
        s.busy_genomes += genomes as f64;
        s.busy_mark = (s.in_flight > 0).then_some(now);
        if s.busy_secs > 1.0 {
            s.busy_secs *= 0.5;
            s.busy_genomes *= 0.5;
        }
        s.rate = Some(s.busy_genomes / s.busy_secs.max(1e-4));
    }

    /// Handle an answer that belongs to an earlier job (a late duplicate).
    fn on_late(&mut self, done: AttemptDone, a: Attempt) -> Result<(), EvalError> {
        self.slots[done.slot].in_flight = self.slots[done.slot].in_flight.saturating_sub(1);
        let evals = match done.result {
            Ok(evals) => evals,
            Err(Failure::Worker(e)) => {
                self.fail_slot(done.slot, e);
                return Ok(());
            }
            Err(Failure::UnknownExperiment) => {
                self.slots[done.slot].knows = None;
                return Ok(());
            }
            Err(Failure::Rejected(_)) => {
                self.slots[done.slot].stats.failures += 1;
                return Ok(());
            }
        };
        let n = evals.len();
        self.account(&a, done.slot, n);
        let Some(f) = &self.finished else {
            return Ok(());
        };
        if f.job != a.job {
            return Ok(());
        }
        let b = &f.batches[a.batch];
        for (k, e) in evals.iter().enumerate() {
            if let Some(what) = bitwise_difference(&f.results[b.start + k], e) {
                let first = b
                    .done_by
                    .map_or("?".to_string(), |s| self.slots[s].stats.worker.clone());
                let err = EvalError::Nondeterministic {
                    genome: b.start + k,
                    generation: f.generation,
                    first_worker: first,
                    second_worker: self.slots[done.slot].stats.worker.clone(),
                    what,
                };
                tracing::error!("{err}");
                return Err(err);
            }
        }
        Ok(())
    }

    fn run_job(&mut self, job: &EvalJob) -> Result<Vec<GenomeEval>, EvalError> {
        let n = job.genomes.len();
        if n == 0 {
            return Ok(Vec::new());
        }
        if job.epochs.is_empty() {
            return Err(common::EvalError::NoEpochs.into());
        }
        let job_id = self.next_job;
        self.next_job += 1;
        let hash = self.hash_of(&job.experiment);
        let mut results: Vec<Option<GenomeEval>> = vec![None; n];
        let mut remaining = n;
        let mut batches: Vec<Batch> = Vec::new();
        let mut requeue: VecDeque<usize> = VecDeque::new();
        let mut cursor = 0usize;
        let mut idle_since: Option<Instant> = None;

        loop {
            // Late answers and probes that arrived meanwhile.
            while let Ok(p) = self.probe_rx.try_recv() {
                self.on_probe(p);
            }
            if self
                .last_resolve
                .is_none_or(|t| t.elapsed() >= self.config.resolve_every)
            {
                self.resolve()?;
            }
            self.start_probes();

            // Dispatch onto every worker with room, least loaded first.
            loop {
                let mut candidates: Vec<usize> = (0..self.slots.len())
                    .filter(|&i| {
                        self.slots[i].state == State::Ready
                            && self.slots[i].in_flight < self.config.max_in_flight
                    })
                    .collect();
                candidates.sort_by_key(|&i| (self.slots[i].in_flight, i));
                let Some(&slot) = candidates.first() else {
                    break;
                };
                if let Some(b) = requeue.pop_front() {
                    if batches[b].done_by.is_none() {
                        self.dispatch(job_id, job, hash, &mut batches, b, slot, false);
                    }
                    continue;
                }
                if cursor < n {
                    let size = self.batch_size(slot, n - cursor, n, job_id, &batches);
                    batches.push(Batch {
                        start: cursor,
                        end: cursor + size,
                        done_by: None,
                        copies: 0,
                        failed_before: false,
                        rejections: 0,
                        duplicated: false,
                    });
                    cursor += size;
                    let b = batches.len() - 1;
                    self.dispatch(job_id, job, hash, &mut batches, b, slot, false);
                    continue;
                }
                // Tail: an idle worker duplicates the oldest outstanding batch.
                if self.slots[slot].in_flight > 0 {
                    break;
                }
                let mut oldest: Option<(Instant, usize)> = None;
                for a in self.attempts.values() {
                    if a.job != job_id {
                        continue;
                    }
                    // A straggler: out for longer than twice the time its
                    // worker needs for everything it holds (a batch queued
                    // behind another is not late), plus a margin for the
                    // scheduler's noise (duplicating sooner wastes cores
                    // that are busy, on a shared machine those of the
                    // worker being duplicated).
                    let b = &batches[a.batch];
                    let held = self.held_by(a.slot, job_id, &batches);
                    let expected = self.slots[a.slot]
                        .rate
                        .filter(|r| *r > 0.0)
                        .map_or(Duration::ZERO, |r| {
                            Duration::from_secs_f64(held.max(b.end - b.start) as f64 / r)
                        });
                    if a.job == job_id
                        && a.slot != slot
                        && b.done_by.is_none()
                        && !b.duplicated
                        && a.started.elapsed() > expected * 2 + STRAGGLER_MARGIN
                        && oldest.is_none_or(|(t, _)| a.started < t)
                    {
                        oldest = Some((a.started, a.batch));
                    }
                }
                let Some((_, b)) = oldest else { break };
                batches[b].duplicated = true;
                self.dispatch(job_id, job, hash, &mut batches, b, slot, true);
            }

            if remaining == 0 {
                break;
            }

            // Nobody can serve: wait, up to worker_wait.
            let serving = self.slots.iter().any(|s| s.state == State::Ready)
                || self.attempts.values().any(|a| a.job == job_id);
            if serving {
                idle_since = None;
            } else {
                let since = *idle_since.get_or_insert_with(Instant::now);
                if since.elapsed() >= self.config.worker_wait {
                    let detail = self
                        .slots
                        .iter()
                        .map(|s| format!("{}: {}", s.label(), s.state_name()))
                        .collect::<Vec<_>>()
                        .join("; ");
                    let detail = if detail.is_empty() {
                        format!(
                            "no worker name resolved ({})",
                            self.config.workers.join(", ")
                        )
                    } else {
                        detail
                    };
                    return Err(EvalError::NoWorkers {
                        waited: self.config.worker_wait,
                        detail,
                    });
                }
            }

            // Wait for the next event (an answer, a probe, a timer).
            let tick = self.next_timer();
            let (rt, done_rx, probe_rx) = (&self.rt, &mut self.done_rx, &mut self.probe_rx);
            let event = rt.block_on(async {
                tokio::select! {
                    Some(d) = done_rx.recv() => Some(Ok(d)),
                    Some(p) = probe_rx.recv() => Some(Err(p)),
                    _ = tokio::time::sleep(tick) => None,
                }
            });
            let done = match event {
                None => continue,
                Some(Err(p)) => {
                    self.on_probe(p);
                    continue;
                }
                Some(Ok(d)) => d,
            };
            let Some(a) = self.attempts.remove(&done.attempt) else {
                continue;
            };
            if a.job != job_id {
                self.on_late(done, a)?;
                continue;
            }
            self.slots[done.slot].in_flight = self.slots[done.slot].in_flight.saturating_sub(1);
            let b = a.batch;
            batches[b].copies = batches[b].copies.saturating_sub(1);
            match done.result {
                Ok(evals) => {
                    self.account(&a, done.slot, evals.len());
                    if a.with_experiment {
                        self.slots[done.slot].knows = Some(hash);
                    }
                    let start = batches[b].start;
                    match batches[b].done_by {
                        None => {
                            for (k, e) in evals.into_iter().enumerate() {
                                results[start + k] = Some(e);
                            }
                            remaining -= batches[b].end - start;
                            batches[b].done_by = Some(done.slot);
                        }
                        Some(first) => {
                            for (k, e) in evals.iter().enumerate() {
                                let held = results[start + k].as_ref();
                                if let Some(what) = held.and_then(|h| bitwise_difference(h, e)) {
                                    let err = EvalError::Nondeterministic {
                                        genome: start + k,
                                        generation: job.generation,
                                        first_worker: self.slots[first].stats.worker.clone(),
                                        second_worker: self.slots[done.slot].stats.worker.clone(),
                                        what,
                                    };
                                    tracing::error!("{err}");
                                    return Err(err);
                                }
                            }
                        }
                    }
                }
                Err(Failure::UnknownExperiment) => {
                    self.slots[done.slot].knows = None;
                    if batches[b].done_by.is_none() && batches[b].copies == 0 {
                        requeue.push_front(b);
                    }
                }
                Err(Failure::Rejected(message)) => {
                    batches[b].rejections += 1;
                    self.slots[done.slot].stats.failures += 1;
                    if batches[b].rejections >= self.config.max_rejections {
                        return Err(EvalError::Rejected {
                            first: batches[b].start,
                            end: batches[b].end,
                            attempts: batches[b].rejections,
                            worker: self.slots[done.slot].stats.worker.clone(),
                            message,
                        });
                    }
                    tracing::warn!(worker = %self.slots[done.slot].label(), "batch rejected: {message}");
                    batches[b].failed_before = true;
                    if batches[b].done_by.is_none() && batches[b].copies == 0 {
                        requeue.push_front(b);
                    }
                }
                Err(Failure::Worker(e)) => {
                    self.fail_slot(done.slot, e);
                    batches[b].failed_before = true;
                    batches[b].duplicated = false;
                    if batches[b].done_by.is_none() && batches[b].copies == 0 {
                        requeue.push_front(b);
                    }
                }
            }
        }
        let results: Vec<GenomeEval> = results.into_iter().flatten().collect();
        self.finished = Some(Finished {
            job: job_id,
            generation: job.generation,
            batches,
            results: results.clone(),
        });
        // Copies still in flight stay in `attempts`: their answers arrive
        // during a later job and are checked against `finished`.
        Ok(results)
    }

    /// How long to sleep at most before looking again (backoff expiries,
    /// stragglers, re-resolution, the worker-wait limit).
    fn next_timer(&self) -> Duration {
        let now = Instant::now();
        let mut t = if self.attempts.is_empty() {
            Duration::from_millis(500)
        } else {
            // Look again soon for stragglers to duplicate.
            Duration::from_millis(10)
        };
        for s in &self.slots {
            if let State::Backoff { until } = s.state {
                t = t.min(until.saturating_duration_since(now));
            }
        }
        t.max(Duration::from_millis(5))
    }
}

/// A status as one line: code, message and the chain of errors under it
/// (a refused TLS handshake is "transport error" on top, its cause below).
fn status_text(s: &tonic::Status) -> String {
    let mut text = format!("{:?}: {}", s.code(), s.message());
    let mut source = std::error::Error::source(s);
    while let Some(e) = source {
        let e_text = e.to_string();
        if !text.contains(&e_text) {
            text.push_str(": ");
            text.push_str(&e_text);
        }
        source = e.source();
    }
    text
}

/// A failure of the connection rather than an answer of the worker.
fn is_transport(s: &tonic::Status) -> bool {
    use tonic::Code;
    matches!(
        s.code(),
        Code::Unavailable | Code::Unknown | Code::Cancelled | Code::Internal
    ) || std::error::Error::source(s).is_some()
}

fn classify(s: &tonic::Status) -> Failure {
    use tonic::Code;
    match s.code() {
        Code::FailedPrecondition if s.message().starts_with("unknown experiment") => {
            Failure::UnknownExperiment
        }
        Code::InvalidArgument | Code::OutOfRange | Code::Unimplemented => {
            Failure::Rejected(status_text(s))
        }
        _ => Failure::Worker(status_text(s)),
    }
}

impl Evaluator for Farm {
    fn evaluate(&mut self, job: &EvalJob) -> Result<Vec<GenomeEval>, EvalError> {
        let span = tracing::info_span!(
            "generation",
            generation = job.generation,
            genomes = job.genomes.len()
        );
        let _enter = span.enter();
        self.run_job(job)
    }

    fn drive(&mut self, body: &mut (dyn FnMut(&mut dyn Evaluator) + Send)) {
        body(self)
    }

    fn stats(&self) -> Vec<WorkerStats> {
        self.slots
            .iter()
            .map(|s| {
                let mut st = s.stats.clone();
                st.state = s.state_name();
                st
            })
            .collect()
    }

    fn describe(&self) -> String {
        let ready = self
            .slots
            .iter()
            .filter(|s| s.state == State::Ready)
            .count();
        format!(
            "gRPC farm: {} worker address(es) from {} ({} ready)",
            self.slots.len(),
            self.config.workers.join(","),
            ready
        )
    }
}
