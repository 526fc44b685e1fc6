//! odah: motion capture of speed skaters → virtual multi-camera videos with exact
//! biomechanical labels (the ODAH-SpeedSkater method).
//!
//! The library is cut by the method's stages, each folder exposing a config
//! type and a `run` that returns its report, which the CLI and the
//! pipeline's jobs both call:
//!
//! - stage 1, [`kinematics`]: cleaning ([`kinematics::clean`]), scaling
//!   ([`kinematics::scale`]), inverse kinematics ([`kinematics::ik`]) and
//!   trial selection ([`kinematics::select`]), as OpenSim's tools do them;
//! - stage 2, [`fit`]: the body mesh fitted to the skeleton's markers and joints;
//! - stage 3, [`render`]: the camera set-ups, labels, raster and video;
//! - stage 4, [`evaluation`]: the baseline estimator and the joint-angle MAE;
//! - [`pipeline`]: the whole job over a study, resumable, with its report.
//!
//! Under them: [`gpu`] (Vulkan context, memory, pipelines, images, timing),
//! [`body`] (body models and skinning), [`skeleton`] (OpenSim models and their
//! kinematics), [`solve`] (damped least squares), [`formats`] (the files
//! people already use), [`synth`] (synthetic studies) and [`bench`](mod@bench).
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
