//! Controllers (SPEC §8): 8 sensor readings in, 2 wheel commands in
//! `[-1, 1]` out (left, right).
//!
//! Precision: controller state and arithmetic are `f32` (twice the SIMD lanes
//! of `f64` on the hot path, and far more precision than 2%-noisy sensors
//! need); geometry and kinematics are `f64`.
//!
//! Interface contract (shared by the epoch runner and the controllers):
//! - [`ControllerSpec`] is the serde configuration (`[controller]` table,
//!   `kind = "mlp" | "esn" | "neat"`).
//! - [`ControllerContext`] holds what is fixed for a whole run (the ESN
//!   reservoir), built once by the master from the spec and the run seed and
//!   shipped to workers; workers never draw it.
//! - [`build`] turns (spec, context, genome) into a ready [`Controller`],
//!   validating the genome (length, finiteness, NEAT structure).

pub mod esn;
pub mod mlp;
pub mod neat;
pub mod tanh;

use serde::{Deserialize, Serialize};

use crate::genome::Genome;

/// Number of sensor inputs.
pub const N_SENSORS: usize = 8;
/// Number of wheel outputs (left, right).
pub const N_WHEELS: usize = 2;

/// A controller with internal state (ESN reservoir, NEAT recurrences).
pub trait Controller {
    /// Back to the start-of-epoch state (`x(0) = 0`).
    fn reset(&mut self);
    /// One step: sensor readings in `[0, 1]` to wheel commands in `[-1, 1]`.
    fn step(&mut self, sensors: &[f32; N_SENSORS], wheels: &mut [f32; N_WHEELS]);
}

/// Which controller, with its architecture parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub enum ControllerSpec {
    Mlp(mlp::MlpSpec),
    Esn(esn::EsnSpec),
    Neat(neat::NeatSpec),
}

impl Default for ControllerSpec {
    fn default() -> Self {
        ControllerSpec::Esn(esn::EsnSpec::default())
    }
}

/// What is fixed for a whole run and travels with the experiment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum ControllerContext {
    /// MLP and NEAT need nothing beyond the genome.
    None,
    /// The ESN's `W` and `W_in`.
    Esn(esn::Reservoir),
}

/// Why a controller could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ControllerError {
    #[error("genome has {got} parameters, the {controller} controller needs {expected}")]
    WrongLength {
        controller: &'static str,
        got: usize,
        expected: usize,
    },
    #[error("genome parameter {index} is not finite ({value})")]
    NonFinite { index: usize, value: f64 },
    #[error("a {controller} controller needs a {expected} genome")]
    WrongGenomeKind {
        controller: &'static str,
        expected: &'static str,
    },
    #[error("the controller context does not match the controller spec: {0}")]
    ContextMismatch(String),
    #[error(transparent)]
    Neat(#[from] crate::neat_net::NetError),
    /// A finite genome value that `f32` cannot hold (`|v| > f32::MAX`).
    #[error("genome parameter {index} ({value}) is beyond the f32 range of the controller")]
    OutOfRange { index: usize, value: f64 },
    /// A malformed controller context (from the network or a file).
    #[error("controller context: {field} {message}")]
    InvalidContext { field: String, message: String },
    /// The controller spec itself is invalid.
    #[error(transparent)]
    Spec(#[from] ControllerSpecError),
    /// No reservoir with a non-zero spectral radius was drawn (see
    /// [`esn::Reservoir::generate`]).
    #[error("no reservoir with a non-zero spectral radius in {attempts} draws (n = {n}, rho = {rho}): raise controller.rho or controller.n")]
    DegenerateReservoir { n: usize, rho: f64, attempts: u32 },
    /// The eigenvalue solver did not converge.
    #[error("the eigenvalue solver did not converge on the {n} x {n} reservoir")]
    EigenSolver { n: usize },
}

/// An invalid value in a [`ControllerSpec`], naming its field (as it is
/// spelled in the experiment file, e.g. `controller.rho`) and the allowed
/// range. Displays as `"{field} {message}"`, e.g.
/// `controller.rho must be in (0, 1], got 0`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{field} {message}")]
pub struct ControllerSpecError {
    /// Dotted path of the field, e.g. `controller.rho`.
    pub field: String,
    /// What is wrong and what is allowed, e.g. `must be in (0, 1], got 0`.
    pub message: String,
}

impl ControllerSpecError {
    pub(crate) fn new(field: &str, message: impl Into<String>) -> Self {
        Self {
            field: format!("controller.{field}"),
            message: message.into(),
        }
    }
}

impl ControllerSpec {
    /// Short name of the controller kind (`"mlp"`, `"esn"`, `"neat"`).
    pub fn kind_name(&self) -> &'static str {
        match self {
            ControllerSpec::Mlp(_) => "mlp",
            ControllerSpec::Esn(_) => "esn",
            ControllerSpec::Neat(_) => "neat",
        }
    }

    /// Length of a dense genome for this controller: `11h + 2` for the MLP
    /// (46 with `h = 4`), `2N` (+18 with direct links) for the ESN, `None`
    /// for NEAT (whose genomes are networks).
    pub fn genome_len(&self) -> Option<usize> {
        match self {
            ControllerSpec::Mlp(m) => Some(m.genome_len()),
            ControllerSpec::Esn(e) => Some(e.genome_len()),
            ControllerSpec::Neat(_) => None,
        }
    }

    /// Check every architecture parameter against its allowed range.
    pub fn validate(&self) -> Result<(), ControllerSpecError> {
        match self {
            ControllerSpec::Mlp(m) => m.validate(),
            ControllerSpec::Esn(e) => e.validate(),
            ControllerSpec::Neat(n) => n.validate(),
        }
    }
}

impl ControllerContext {
    /// Draw the run's fixed context from the spec and a seed: the ESN
    /// reservoir (see [`esn::Reservoir::generate`]), nothing otherwise. Done
    /// once per run, by the master.
    pub fn generate(spec: &ControllerSpec, seed: u64) -> Result<Self, ControllerError> {
        spec.validate()?;
        match spec {
            ControllerSpec::Esn(e) => {
                Ok(ControllerContext::Esn(esn::Reservoir::generate(e, seed)?))
            }
            ControllerSpec::Mlp(_) | ControllerSpec::Neat(_) => Ok(ControllerContext::None),
        }
    }

    /// Check a received context against the spec (worker side): the right
    /// variant, dimensions equal to `N`, indices in range, sorted without
    /// duplicates, finite values representable in `f32`, size caps.
    pub fn validate(&self, spec: &ControllerSpec) -> Result<(), ControllerError> {
        match (spec, self) {
            (ControllerSpec::Esn(e), ControllerContext::Esn(r)) => r.validate(e),
            (ControllerSpec::Mlp(_) | ControllerSpec::Neat(_), ControllerContext::None) => Ok(()),
            (s, ControllerContext::None) => Err(ControllerError::ContextMismatch(format!(
                "the {} controller needs a reservoir, the context has none",
                s.kind_name()
            ))),
            (s, ControllerContext::Esn(_)) => Err(ControllerError::ContextMismatch(format!(
                "the {} controller takes no reservoir, the context has one",
                s.kind_name()
            ))),
        }
    }
}

/// Check that every value of a dense genome is finite and fits in `f32`;
/// returns the `f32` values.
pub(crate) fn dense_f32(genome: &[f64]) -> Result<Vec<f32>, ControllerError> {
    // One allocation of the right size (a `collect` into a `Result` cannot
    // know the length and grows the vector by doubling).
    let mut out = Vec::with_capacity(genome.len());
    for (index, &value) in genome.iter().enumerate() {
        out.push(f32_gene(index, value)?);
    }
    Ok(out)
}

/// Gene `index` of a dense genome as `f32`, refused by name when it is not
/// finite or does not fit (what [`dense_f32`] checks of each gene).
#[inline]
pub(crate) fn f32_gene(index: usize, value: f64) -> Result<f32, ControllerError> {
    if !value.is_finite() {
        Err(ControllerError::NonFinite { index, value })
    } else if value.abs() > f32::MAX as f64 {
        Err(ControllerError::OutOfRange { index, value })
    } else {
        Ok(value as f32)
    }
}

/// Build a ready controller from (spec, context, genome), validating the
/// genome (kind, length, finiteness, NEAT structure) and the context against
/// the spec. Cost: `O(genome + reservoir)`, small next to one epoch.
pub fn build(
    spec: &ControllerSpec,
    ctx: &ControllerContext,
    genome: &Genome,
) -> Result<Box<dyn Controller + Send>, ControllerError> {
    ctx.validate(spec)?;
    match (spec, ctx, genome) {
        (ControllerSpec::Mlp(m), _, Genome::Dense(g)) => Ok(Box::new(mlp::Mlp::new(m, g)?)),
        (ControllerSpec::Esn(e), ControllerContext::Esn(r), Genome::Dense(g)) => {
            Ok(Box::new(esn::Esn::new(e, r, g)?))
        }
        (ControllerSpec::Neat(n), _, Genome::Neat(desc)) => {
            Ok(Box::new(neat::NeatController::new(n, desc)?))
        }
        (ControllerSpec::Neat(_), _, Genome::Dense(_)) => Err(ControllerError::WrongGenomeKind {
            controller: "neat",
            expected: "network (Genome::Neat)",
        }),
        (s, _, Genome::Neat(_)) => Err(ControllerError::WrongGenomeKind {
            controller: s.kind_name(),
            expected: "dense (Genome::Dense)",
        }),
        (ControllerSpec::Esn(_), ControllerContext::None, _) => Err(
            ControllerError::ContextMismatch("the esn controller needs a reservoir".into()),
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn controllers_build_from_spec_context_and_genome() {
        let esn = ControllerSpec::default();
        assert_eq!(esn.genome_len(), Some(200));
        let ctx = ControllerContext::generate(&esn, 42).unwrap();
        assert_eq!(ctx.validate(&esn), Ok(()));
        let mut c = build(&esn, &ctx, &Genome::Dense(vec![0.1; 200])).unwrap();
        let mut w = [0.0; 2];
        c.step(&[0.5; 8], &mut w);
        assert!(w.iter().all(|v| v.abs() <= 1.0));

        let mlp = ControllerSpec::Mlp(mlp::MlpSpec::default());
        assert_eq!(mlp.genome_len(), Some(46));
        let none = ControllerContext::generate(&mlp, 42).unwrap();
        assert_eq!(none, ControllerContext::None);
        assert!(build(&mlp, &none, &Genome::Dense(vec![0.0; 46])).is_ok());

        let direct = ControllerSpec::Esn(esn::EsnSpec {
            n: 50,
            direct_links: true,
            ..Default::default()
        });
        assert_eq!(direct.genome_len(), Some(118));
        let neat = ControllerSpec::Neat(neat::NeatSpec::default());
        assert_eq!(neat.genome_len(), None);
        let desc = neat::random_desc(3, 2, 0);
        assert!(build(&neat, &ControllerContext::None, &Genome::Neat(desc)).is_ok());
    }

    #[test]
    fn controllers_build_refuses_mismatches_and_bad_genomes() {
        let esn = ControllerSpec::Esn(esn::EsnSpec {
            n: 20,
            ..Default::default()
        });
        let ctx = ControllerContext::generate(&esn, 1).unwrap();
        let mlp = ControllerSpec::Mlp(mlp::MlpSpec::default());
        let neat = ControllerSpec::Neat(neat::NeatSpec::default());
        let dense = |n: usize| Genome::Dense(vec![0.0; n]);
        assert!(matches!(
            build(&esn, &ControllerContext::None, &dense(40)),
            Err(ControllerError::ContextMismatch(_))
        ));
        assert!(matches!(
            build(&mlp, &ctx, &dense(46)),
            Err(ControllerError::ContextMismatch(_))
        ));
        assert_eq!(
            build(&esn, &ctx, &dense(41)).err(),
            Some(ControllerError::WrongLength {
                controller: "esn",
                got: 41,
                expected: 40
            })
        );
        let mut g = vec![0.0; 40];
        g[39] = f64::NAN;
        assert!(matches!(
            build(&esn, &ctx, &Genome::Dense(g)),
            Err(ControllerError::NonFinite { index: 39, .. })
        ));
        assert!(matches!(
            build(&neat, &ControllerContext::None, &dense(3)),
            Err(ControllerError::WrongGenomeKind {
                controller: "neat",
                ..
            })
        ));
        assert!(matches!(
            build(
                &mlp,
                &ControllerContext::None,
                &Genome::Neat(Default::default())
            ),
            Err(ControllerError::WrongGenomeKind {
                controller: "mlp",
                ..
            })
        ));
        let other = ControllerSpec::Esn(esn::EsnSpec {
            n: 21,
            ..Default::default()
        });
        assert!(matches!(
            ctx.validate(&other),
            Err(ControllerError::InvalidContext { .. })
        ));
        let bad = ControllerSpec::Esn(esn::EsnSpec {
            rho: 0.0,
            ..Default::default()
        });
        assert_eq!(
            ControllerContext::generate(&bad, 0)
                .unwrap_err()
                .to_string(),
            "controller.rho must be in (0, 1], got 0"
        );
    }

    #[test]
    fn controllers_spec_parses_from_toml_like_json() {
        let spec: ControllerSpec =
            serde_json::from_str(r#"{"kind": "esn", "n": 50, "rho": 0.2}"#).unwrap();
        assert_eq!(
            spec,
            ControllerSpec::Esn(esn::EsnSpec {
                n: 50,
                rho: 0.2,
                ..Default::default()
            })
        );
    }
}
