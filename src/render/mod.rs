//! Rendering: cameras and the raster passes that draw posed bodies.

pub mod appearance;
pub mod body_pass;
pub mod camera;
pub mod camera_setups;
pub mod capture;
pub mod flow;
pub mod labels;
pub mod rink;
pub mod still;
pub mod texture;
pub mod tracking;
pub mod video;
pub mod writer;

pub use appearance::{Appearance, Features, Look};
pub use body_pass::{BodyMesh, BodyRenderer, SceneMesh, ShadowBox};
pub use camera::Camera;
pub use texture::Texture;
