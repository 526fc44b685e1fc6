//! Rendering: cameras and the raster passes that draw posed bodies.

pub mod body_pass;
pub mod camera;
pub mod setups;

pub use body_pass::{BodyMesh, BodyRenderer};
pub use camera::Camera;
