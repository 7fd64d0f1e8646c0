//! The crate-level error: one variant per concern, each carrying the field,
//! the genome or the epoch it is about.

use crate::controller::ControllerError;
use crate::epoch::EpochError;
use crate::eval::EvalError;
use crate::spec::SpecError;

/// Any error of this crate.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Error {
    /// A bad experiment specification (names the field).
    #[error(transparent)]
    Spec(#[from] SpecError),
    /// A controller that cannot be built or a context that does not match.
    #[error(transparent)]
    Controller(#[from] ControllerError),
    /// A bad epoch description.
    #[error(transparent)]
    Epoch(#[from] EpochError),
    /// A batch that cannot be evaluated (names the genome).
    #[error(transparent)]
    Eval(#[from] EvalError),
}
