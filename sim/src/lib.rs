//! The G1 world every actor steps.
pub mod robot;
pub mod scene;
