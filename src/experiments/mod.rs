//! Experiments over many runs: every formation strategy flown on one scenario and tabulated
//! ([`compare`]), and grids of runs over configuration values and seeds ([`sweep`]).
pub mod compare;
pub mod sweep;
