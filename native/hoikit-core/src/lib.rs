//! hoikit core: body models, mocap formats and geometry. No Python, no Blender.
pub mod error;
pub mod model;

pub use error::{ModelError, Result};
pub use model::{BodyModel, ModelKind};
