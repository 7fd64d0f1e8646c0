//! # master
//!
//! The master process of the Tolman-maze evaluation cluster: the optimisers
//! (CMA-ES and NEAT behind one ask/tell trait, [`optim::Optimizer`]), the
//! Vickrey fitness-thresholding transform, and (as they land) the generation
//! loop, the farm of workers and the command-line interface.

pub mod bench;
pub mod cli;
pub mod compare;
pub mod config;
pub mod eval;
pub mod optim;
pub mod progress;
pub mod report;
pub mod run;
