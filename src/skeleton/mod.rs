//! OpenSim skeletal models and their forward kinematics.
//!
//! [`model`] holds the model as read from an .osim file, [`functions`] the
//! OpenSim function types, [`fk`] the exact f64 forward kinematics (and the
//! flattened "kinematic program" a GPU pass can mirror), [`cli`] the logic of
//! the `odah model info` and `odah fk` commands.

pub mod fk;
pub mod fk_gpu;
pub mod functions;
pub mod model;

pub use fk::{KinematicProgram, Pose, Transform};
pub use model::Model;
