//! Fitting bodies and rigid objects to markers and joint targets (thesis §2.4, Table 2.1).
//! The body solver is described in this crate's README.md.
pub mod grasp;
pub mod layout;
pub mod rigid;

mod body;
mod geom;
mod limits;
mod markers;
mod progress;
mod rig;
mod setup;
mod solve;
mod subject;
mod surface;
mod track;
#[cfg(test)]
mod testmodel;

pub use body::{fit_body, fit_joints, BodyFit, BodyFitOptions, JointSet};
pub use markers::{MarkerSpec, Placement};
pub use progress::Progress;
pub use subject::{SubjectOptions, SubjectReport};
pub use solve::Weights;
pub use track::{flags, Motion, Observations, TrackOptions};

/// A fit that could not run: bad input (names what and why) or a cancel request.
#[derive(Debug, thiserror::Error)]
pub enum FitError {
    #[error("{0}")]
    Invalid(String),
    #[error("cancelled")]
    Cancelled,
}

pub(crate) fn invalid<T>(msg: impl Into<String>) -> Result<T, FitError> {
    Err(FitError::Invalid(msg.into()))
}
