//! Body models (SMPL-X layout), the built-in default body and skinning.

pub mod default;
pub mod lbs;
pub mod lbs_gpu;
pub mod model;
pub mod pose;
pub mod preview;

pub use default::{default_body, DefaultBodyOptions};
pub use lbs::PoseParams;
pub use model::{BodyModel, UvMap};
