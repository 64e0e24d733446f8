//! A simulated robot for tiltscan: a world to scan, an LMS291-S05 and a PowerCube hinge that
//! answer like the real devices, served in-process or on pseudo-terminals.

pub mod capture;
pub mod fault;
pub mod line;
pub mod lms291;
pub mod pitch;
pub mod powercube;
pub mod slcan_adapter;
pub mod world;
