//! The thesis' networks on candle (CPU, or CUDA with the `cuda` feature), loaded from the
//! official checkpoints: PyTorch ZIP and legacy `.pt` files read through hoikit-core's safe
//! pickle VM (nothing in a file is ever run), or safetensors. Keys and shapes are checked
//! strictly against the architecture (official-models.md Appendix A).
pub mod bps;
pub mod checkpoint;
pub mod features;
pub mod net;
pub mod layers;

pub use candle_core::Device;
pub use checkpoint::{Checkpoint, CheckpointError};
