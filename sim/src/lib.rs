//! The G1 world every actor steps.
pub mod layouts;
pub mod obs;
pub mod robot;
pub mod scene;
pub mod state;
pub mod tof;
