//! Stage 1 of the method: the kinematics of a skater from marker trials.
//! Clean the trials ([`clean`]), scale the generic OpenSim model to the
//! subject ([`scale`]), solve inverse kinematics ([`ik`]) and keep the trials
//! whose marker errors are within the method's limits ([`metrics`],
//! [`select`]); [`forward`] runs a model forwards (`odah fk`, `odah model info`).

pub mod clean;
pub mod forward;
pub mod ik;
pub mod metrics;
pub mod scale;
pub mod select;
