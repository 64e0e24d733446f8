//! The robot-side half of tiltscan: transports, device drivers, capture and storage.
//!
//! The binary `tiltscand` is a thin layer over this library; all protocol logic lives in
//! `tiltscan-protocol`.

pub mod capture;

pub mod config;

pub mod decode;

pub mod hinge;
pub mod lms;

pub mod store;

pub mod throttle;

pub mod transport;

pub mod service;
