//! An [`Experiment`]: a validated [`ExperimentSpec`] plus its
//! [`ControllerContext`] (the ESN reservoir), which is everything a worker
//! needs besides the epochs and the genomes.
//!
//! The master builds it with [`Experiment::new`] (drawing the reservoir from
//! the run seed, stream `"reservoir"`); a worker rebuilds it from what it
//! received with [`Experiment::from_parts`], which validates both halves and
//! their match. Deserialising goes through the same validation.

use serde::{Deserialize, Serialize};

use crate::controller::ControllerContext;
use crate::error::Error;
use crate::lockstep::LaneContext;
use crate::seeds::{derive, TAG_RESERVOIR};
use crate::spec::ExperimentSpec;

/// A validated spec and the run's fixed controller context.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "ExperimentParts")]
pub struct Experiment {
    spec: ExperimentSpec,
    context: ControllerContext,
    /// The context laid out for the lane kernels, built once (a function of
    /// the two fields above).
    #[serde(skip)]
    lanes: LaneContext,
}

/// The unvalidated wire/file form of an [`Experiment`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ExperimentParts {
    pub spec: ExperimentSpec,
    pub context: ControllerContext,
}

impl TryFrom<ExperimentParts> for Experiment {
    type Error = Error;
    fn try_from(p: ExperimentParts) -> Result<Self, Error> {
        Experiment::from_parts(p.spec, p.context)
    }
}

impl Experiment {
    /// Master side: validate `spec` and draw its context from `run_seed`
    /// (seed `derive(run_seed, "reservoir", 0, 0)`).
    pub fn new(spec: ExperimentSpec, run_seed: u64) -> Result<Self, Error> {
        spec.validate()?;
        let seed = derive(run_seed, TAG_RESERVOIR, 0, 0);
        let context = ControllerContext::generate(&spec.controller, seed)?;
        Self::with_lanes(spec, context)
    }

    fn with_lanes(spec: ExperimentSpec, context: ControllerContext) -> Result<Self, Error> {
        let lanes = LaneContext::new(&spec.controller, &context)?;
        Ok(Self {
            spec,
            context,
            lanes,
        })
    }

    /// Worker side: validate the spec, the context, and that they match.
    pub fn from_parts(spec: ExperimentSpec, context: ControllerContext) -> Result<Self, Error> {
        spec.validate()?;
        context.validate(&spec.controller)?;
        Self::with_lanes(spec, context)
    }

    /// The specification.
    pub fn spec(&self) -> &ExperimentSpec {
        &self.spec
    }

    /// The controller context (the ESN reservoir, or nothing).
    pub fn context(&self) -> &ControllerContext {
        &self.context
    }

    /// The controller context laid out for [`crate::lockstep`] (built once,
    /// with the experiment).
    pub fn lane_context(&self) -> &LaneContext {
        &self.lanes
    }

    /// Back to the parts (e.g. to send them).
    pub fn into_parts(self) -> ExperimentParts {
        ExperimentParts {
            spec: self.spec,
            context: self.context,
        }
    }
}
