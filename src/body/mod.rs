//! Body models (SMPL-X layout), the built-in default body and skinning.

pub mod model;

pub use model::BodyModel;
