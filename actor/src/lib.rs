//! Actor process: steps N batched G1 envs, runs CPU inference with the
//! newest weights it has, publishes trajectory and demo chunks and episode
//! statistics over Zenoh and holds a liveliness token. Lands with the
//! distributed-PPO issue; the crate is reserved in the workspace so the
//! layering in ARCHITECTURE.md is fixed from the start.
