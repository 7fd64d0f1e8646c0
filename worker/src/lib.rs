//! # worker
//!
//! A stateless gRPC worker of the Tolman-maze cluster: it serves
//! `tolman.v1.Evaluator` (the handshake and batch evaluation), the standard
//! `grpc.health.v1` service and server reflection.
//!
//! - CPU work runs on a dedicated rayon pool ([`pool::CpuPool`]) sized to the
//!   cores, never on tokio's threads.
//! - Every request is converted and validated by `proto::convert`; an invalid
//!   one is answered `INVALID_ARGUMENT` naming the field.
//! - Decoded experiments are cached by content hash in a bounded cache
//!   ([`cache::ExperimentCache`]); a worker holds nothing a restart would lose.
//! - With a token, every call but health needs `authorization: Bearer <token>`
//!   (compared in constant time, [`auth::TokenCheck`]).
//!
//! Shutdown protocol ([`serve`]): when the shutdown future completes, health
//! turns NOT_SERVING, the listener stops accepting, in-flight requests run to
//! completion and their replies are sent, then `serve` returns.
//!
//! ```no_run
//! # async fn demo() -> Result<(), worker::WorkerError> {
//! let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await?;
//! let config = worker::WorkerConfig::default();
//! worker::serve(listener, config, None, std::future::pending::<()>()).await
//! # }
//! ```

pub mod auth;
pub mod cache;
mod cli;
pub mod pool;
mod server;
pub mod service;

pub use cli::{cli_main, Args};
pub use server::{serve, WorkerConfig, WorkerError};
