//! Body models (SMPL-X layout), the built-in default body and skinning.

pub mod lbs;
pub mod model;

pub use lbs::PoseParams;
pub use model::BodyModel;
