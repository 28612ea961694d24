//! The pure core: the paper's method (guidance, error feedback, formation geometry, assignment,
//! mission timeline) and the physics (airframe, wind, energy). No I/O, no clocks, no IPC.
pub mod airframe;
pub mod assignment;
pub mod config;
pub mod deployment;
pub mod energy;
pub mod error_feedback;
pub mod faults;
pub mod formation;
pub mod geodesy;
pub mod geometry;
pub mod guidance;
pub mod host_faults;
pub mod link;
pub mod mission;
pub mod path;
pub mod series;
pub mod testbed;
pub mod wind;
