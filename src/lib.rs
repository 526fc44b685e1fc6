//! odah: motion capture of speed skaters → virtual multi-camera videos with exact
//! biomechanical labels (the ODAH-SpeedSkater method).
//!
//! The library is cut by responsibility: [`gpu`] owns Vulkan, [`formats`] reads and
//! writes the files people already use, [`body`] holds body models and skinning,
//! [`skeleton`] the OpenSim models and their kinematics, [`ik`] inverse
//! kinematics on them (with [`solve`], the damped least squares) and
//! [`metrics`] the method's accuracy metrics and trial selection, [`clean`] the
//! cleaning of trials and the systematic marker-offset correction; [`fit`] the
//! body fit (stage 2), [`render`] the cameras and the rink (stage 3), [`eval`]
//! and [`baseline`] stage 4, and [`pipeline`] and [`report`] the whole job.
#![warn(missing_docs)]

pub mod bench;
pub mod body;
pub mod error;
pub mod evaluation;
pub mod fit;
pub mod formats;
pub mod gpu;
pub mod kinematics;
pub mod pipeline;
pub mod progress;
pub mod render;
pub mod skeleton;
pub mod solve;
pub mod synth;

pub use error::{Error, Result};
