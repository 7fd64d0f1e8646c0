//! # proto
//!
//! The evaluator protocol of the cluster, package `tolman.v1`
//! (`proto/tolman/v1/evaluator.proto`, whose comments document every field),
//! and the one place where wire types become domain types.
//!
//! - [`wire`]: the generated prost messages and tonic client/server.
//! - [`FILE_DESCRIPTOR_SET`]: for server reflection (grpcurl, Python).
//! - [`PROTOCOL_VERSION`], [`FINGERPRINT`]: what the handshake compares.
//! - [`convert`]: `TryFrom` between wire and domain types, validating once;
//!   errors name the field (`genomes[3].dense.values[17]: not finite`).

pub mod convert;

/// The generated code for `tolman.v1`. Nothing outside this crate's
/// conversions and the gRPC plumbing should handle these types.
#[allow(clippy::all, missing_docs)]
pub mod wire {
    tonic::include_proto!("tolman.v1");
}

/// The encoded `FileDescriptorSet` of `tolman.v1`, for server reflection.
pub const FILE_DESCRIPTOR_SET: &[u8] =
    include_bytes!(concat!(env!("OUT_DIR"), "/tolman_v1_descriptor.bin"));

/// The protocol version this build speaks (the `v1` of `tolman.v1`).
pub const PROTOCOL_VERSION: u32 = 1;

/// The build/simulator fingerprint: `sim-` and 16 hex digits of a SHA-256
/// over the simulator's sources (`common`), the `.proto` file and the target
/// architecture. Master and workers must agree on it.
pub const FINGERPRINT: &str = env!("TOLMAN_SIM_FINGERPRINT");

/// The fully qualified gRPC service name (for health and reflection).
pub const SERVICE_NAME: &str = "tolman.v1.Evaluator";
