//! Experiments over many runs: every formation strategy flown on one scenario and tabulated
//! ([`compare`]) and over a grid of radio conditions ([`link_sweep`]), and grids of runs over configuration values and seeds ([`sweep`]).
pub mod compare;
pub mod link_sweep;
pub mod sweep;
