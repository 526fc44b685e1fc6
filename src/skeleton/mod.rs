//! OpenSim skeletal models and their forward kinematics.
