//! OpenSim skeletal models and their forward kinematics.
//!
//! [`model`] holds the model as read from an .osim file, [`functions`] the
//! OpenSim function types, [`fk`] the exact f64 forward kinematics (and the
//! flattened "kinematic program" a GPU pass can mirror) and [`fk_gpu`] that
//! pass, batched over frames, beside its f64 twin.

pub mod fk;
pub mod fk_gpu;
pub mod functions;
pub mod model;

pub use fk::{KinematicProgram, Pose, Transform};
pub use model::Model;
