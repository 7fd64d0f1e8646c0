//! # common
//!
//! The stochastic Tolman maze experiment as a pure, synchronous, seeded
//! library (no I/O, no async, no global state).

pub mod controller;
pub mod genome;
pub mod neat_net;

pub use genome::Genome;
pub use neat_net::{
    NeatLimits, NeatLink, NeatNetwork, NeatNetworkDesc, NeatNode, NeatNodeKind, NetError,
};
