//! hoikit core: body models, mocap formats and geometry. No Python, no Blender.
pub mod amass;
pub mod bvh;
pub mod c3d;
pub mod error;
pub mod export;
pub mod grab;
pub mod lbs;
pub mod mesh;
pub mod model;
pub mod npz;
pub mod obj;
pub mod open_body;
pub mod open_shape;
pub mod pickle;
pub mod ply;
pub mod pose;
pub mod resample;
pub mod rotation;

pub use error::{ModelError, Result};
pub use model::{BodyModel, ModelKind};
