//! The command line: parse (clap), then validate into a [`WorkerConfig`] in
//! a second step, then serve until SIGTERM or ctrl-c.

use std::net::{SocketAddr, ToSocketAddrs};
use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use tonic::transport::{Certificate, Identity, ServerTlsConfig};

use crate::server::{serve, WorkerConfig, WorkerError};

/// A stateless gRPC worker that evaluates genomes on the stochastic Tolman
/// maze for a master (`master run --workers host:port,...`).
#[derive(Debug, Clone, Parser)]
#[command(name = "worker", version)]
pub struct Args {
    /// Address to listen on. A non-loopback address needs --token-file or
    /// mutual TLS (--tls-cert, --tls-key, --client-ca), or --insecure.
    /// Port 0 picks a free port; the bound address is printed on stdout.
    #[arg(long, default_value = "127.0.0.1:50051")]
    pub listen: String,
    /// Evaluation threads (default: all available cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// File holding the shared bearer token (surrounding whitespace is
    /// ignored); masters must present the same one.
    #[arg(long)]
    pub token_file: Option<PathBuf>,
    /// PEM certificate chain for TLS (with --tls-key).
    #[arg(long, requires = "tls_key")]
    pub tls_cert: Option<PathBuf>,
    /// PEM private key for TLS (with --tls-cert).
    #[arg(long, requires = "tls_cert")]
    pub tls_key: Option<PathBuf>,
    /// PEM CA certificate: require client certificates signed by it
    /// (mutual TLS).
    #[arg(long, requires = "tls_cert")]
    pub client_ca: Option<PathBuf>,
    /// Allow a non-loopback address without a token or mutual TLS.
    #[arg(long)]
    pub insecure: bool,
    /// Decoded experiments kept in the cache (a run uses one, so this many
    /// runs can share the worker at once without resending theirs), and
    /// twice as many sets of prepared epochs (each run's current and next
    /// generation's).
    #[arg(long, default_value_t = 32)]
    pub cache: usize,
    /// Testing only: announce and require this protocol version.
    #[arg(long, hide = true)]
    pub protocol_version: Option<u32>,
    /// Testing only: announce and require this build fingerprint.
    #[arg(long, hide = true)]
    pub fingerprint: Option<String>,
}

/// A validated command line.
#[derive(Debug)]
pub struct Validated {
    /// Where to bind.
    pub addr: SocketAddr,
    /// How to serve.
    pub config: WorkerConfig,
    /// TLS, if asked for.
    pub tls: Option<ServerTlsConfig>,
}

fn read(path: &PathBuf, flag: &str) -> Result<Vec<u8>, WorkerError> {
    std::fs::read(path)
        .map_err(|e| WorkerError::Config(format!("--{flag} {}: {e}", path.display())))
}

impl Args {
    /// Check the flags and read the files they name.
    pub fn validate(&self) -> Result<Validated, WorkerError> {
        let addr = self
            .listen
            .to_socket_addrs()
            .map_err(|e| WorkerError::Config(format!("--listen {}: {e}", self.listen)))?
            .next()
            .ok_or_else(|| {
                WorkerError::Config(format!("--listen {}: resolves to no address", self.listen))
            })?;
        let mut config = WorkerConfig::default();
        if let Some(t) = self.threads {
            if t == 0 {
                return Err(WorkerError::Config("--threads must be at least 1".into()));
            }
            config.threads = t;
        }
        config.cache_capacity = self.cache.max(1);
        if let Some(path) = &self.token_file {
            let raw = read(path, "token-file")?;
            let token = String::from_utf8(raw)
                .map_err(|_| WorkerError::Config("--token-file: not UTF-8".into()))?
                .trim()
                .to_string();
            if token.is_empty() {
                return Err(WorkerError::Config(format!(
                    "--token-file {}: the file is empty",
                    path.display()
                )));
            }
            config.token = Some(token);
        }
        let tls = match (&self.tls_cert, &self.tls_key) {
            (Some(cert), Some(key)) => {
                let identity = Identity::from_pem(read(cert, "tls-cert")?, read(key, "tls-key")?);
                let mut tls = ServerTlsConfig::new().identity(identity);
                if let Some(ca) = &self.client_ca {
                    tls = tls.client_ca_root(Certificate::from_pem(read(ca, "client-ca")?));
                }
                Some(tls)
            }
            _ => None,
        };
        let authenticated = config.token.is_some() || self.client_ca.is_some();
        if !addr.ip().is_loopback() && !authenticated && !self.insecure {
            return Err(WorkerError::Config(format!(
                "refusing to listen on non-loopback {addr} without authentication: \
                 give --token-file, or mutual TLS (--tls-cert, --tls-key, --client-ca), \
                 or --insecure if the network is trusted"
            )));
        }
        if let Some(v) = self.protocol_version {
            config.protocol_version = v;
        }
        if let Some(f) = &self.fingerprint {
            config.fingerprint = f.clone();
        }
        Ok(Validated { addr, config, tls })
    }
}

async fn shutdown_signal() {
    let ctrl_c = tokio::signal::ctrl_c();
    #[cfg(unix)]
    {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut term) => {
                tokio::select! {
                    _ = ctrl_c => {},
                    _ = term.recv() => {},
                }
            }
            Err(_) => {
                let _ = ctrl_c.await;
            }
        }
    }
    #[cfg(not(unix))]
    {
        let _ = ctrl_c.await;
    }
}

async fn run(v: Validated) -> Result<(), WorkerError> {
    let listener = tokio::net::TcpListener::bind(v.addr)
        .await
        .map_err(|e| WorkerError::Config(format!("cannot listen on {} (--listen): {e}", v.addr)))?;
    let local = listener.local_addr()?;
    // The one line on stdout: scripts and tests read the bound port here.
    println!("worker listening on {local}");
    serve(listener, v.config, v.tls, shutdown_signal()).await
}

/// The `worker` binary: parse, validate, serve until SIGTERM/ctrl-c.
/// Exit codes: 0 after a clean shutdown, 2 for a bad command line, 1 for a
/// failure while serving.
pub fn cli_main() -> ExitCode {
    let args = Args::parse();
    let _ = tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                // tonic logs refused TLS handshakes ("tls accept error",
                // with the reason) at debug: an operator wants to see them.
                .unwrap_or_else(|_| {
                    tracing_subscriber::EnvFilter::new(
                        "info,tonic::transport::server::io_stream=debug",
                    )
                }),
        )
        .with_writer(std::io::stderr)
        .try_init();
    let validated = match args.validate() {
        Ok(v) => v,
        Err(e) => {
            eprintln!("worker: {e}");
            return ExitCode::from(2);
        }
    };
    // Network I/O only: two threads are plenty, the CPU pool is separate.
    let rt = match tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .thread_name("worker-io")
        .enable_all()
        .build()
    {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("worker: cannot start the async runtime: {e}");
            return ExitCode::from(1);
        }
    };
    match rt.block_on(run(validated)) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("worker: {e}");
            ExitCode::from(1)
        }
    }
}
