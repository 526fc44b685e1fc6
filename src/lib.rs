//! odah: motion capture of speed skaters → virtual multi-camera videos with exact
//! biomechanical labels (the ODAH-SpeedSkater method).
//!
//! The library is cut by responsibility: [`gpu`] owns Vulkan, [`formats`] reads and
//! writes the files people already use, [`body`] holds body models and skinning,
//! [`skeleton`] the OpenSim models and their kinematics.
#![warn(missing_docs)]

pub mod body;
pub mod commands;
pub mod error;
pub mod formats;
pub mod gpu;
pub mod render;
pub mod skeleton;

pub use error::{Error, Result};
