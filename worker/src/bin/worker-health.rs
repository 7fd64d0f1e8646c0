//! `worker-health`: a tiny `grpc.health.v1` probe, for health checks in
//! images that have no shell and no `grpc_health_probe` (the scratch images
//! of `deploy/`).
//!
//! ```text
//! worker-health --addr 127.0.0.1:50051 [--token-file F] [--service NAME] [--timeout SECS]
//! ```
//!
//! Prints the status and exits 0 when the worker answers SERVING, 1 on
//! anything else (NOT_SERVING, unknown service, unreachable, timeout, a bad
//! command line): Docker reads 0 as healthy and 1 as unhealthy. Plaintext
//! only; the health service needs no token, but one is sent when given so
//! that the probe keeps working if health is ever put behind it.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::{bail, Context, Result};
use clap::Parser;
use tonic::metadata::MetadataValue;
use tonic::transport::Endpoint;
use tonic_health::pb::health_check_response::ServingStatus;
use tonic_health::pb::health_client::HealthClient;
use tonic_health::pb::HealthCheckRequest;

/// Ask a worker's gRPC health service whether it is SERVING (exit 0) or not
/// (exit 1).
#[derive(Debug, Parser)]
#[command(name = "worker-health", version)]
struct Args {
    /// The worker, as host:port (a name is resolved).
    #[arg(long)]
    addr: String,
    /// File holding the shared bearer token (surrounding whitespace is
    /// ignored), sent as `authorization: Bearer <token>`.
    #[arg(long)]
    token_file: Option<PathBuf>,
    /// The service to ask about; empty: the server as a whole.
    #[arg(long, default_value = "")]
    service: String,
    /// Give up after this many seconds (connect and call each).
    #[arg(long, default_value_t = 3)]
    timeout: u64,
}

fn main() -> ExitCode {
    let args = match Args::try_parse() {
        Ok(args) => args,
        Err(e) => {
            let _ = e.print();
            // --help and --version are not failures.
            return if e.use_stderr() {
                ExitCode::from(1)
            } else {
                ExitCode::SUCCESS
            };
        }
    };
    let runtime = match tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
    {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("worker-health: cannot start the async runtime: {e}");
            return ExitCode::from(1);
        }
    };
    match runtime.block_on(probe(&args)) {
        Ok(ServingStatus::Serving) => {
            println!("{}: SERVING", args.addr);
            ExitCode::SUCCESS
        }
        Ok(status) => {
            println!("{}: {}", args.addr, status.as_str_name());
            ExitCode::from(1)
        }
        Err(e) => {
            eprintln!("worker-health: {}: {e:#}", args.addr);
            ExitCode::from(1)
        }
    }
}

async fn probe(args: &Args) -> Result<ServingStatus> {
    let timeout = Duration::from_secs(args.timeout.max(1));
    let token = match &args.token_file {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("--token-file {}", path.display()))?;
            let token = text.trim();
            if token.is_empty() {
                bail!("--token-file {}: the file is empty", path.display());
            }
            Some(
                MetadataValue::try_from(format!("Bearer {token}")).with_context(|| {
                    format!("--token-file {}: not a header value", path.display())
                })?,
            )
        }
        None => None,
    };
    let endpoint = Endpoint::from_shared(format!("http://{}", args.addr))
        .with_context(|| format!("--addr {}: not host:port", args.addr))?
        .connect_timeout(timeout)
        .timeout(timeout);
    let channel = tokio::time::timeout(timeout, endpoint.connect())
        .await
        .context("connect timed out")?
        .context("cannot connect")?;
    let mut request = tonic::Request::new(HealthCheckRequest {
        service: args.service.clone(),
    });
    if let Some(value) = token {
        request.metadata_mut().insert("authorization", value);
    }
    let reply = HealthClient::new(channel)
        .check(request)
        .await
        .context("health check failed")?;
    Ok(reply.into_inner().status())
}
