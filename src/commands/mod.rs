//! What each `odah` subcommand does, as library functions so that tests can
//! call them and the binary stays a thin argument parser.

pub mod bench_fk;
pub mod bench_ik;
pub mod bench_lbs;
pub mod body;
pub mod select;
