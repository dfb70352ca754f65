//! tch networks shared by actor, learner and deploy: the backbone
//! actor-critic with CNN ray encoders, the GRU local planner and the
//! observation normaliser, with safetensors I/O so PyTorch can load the
//! weights. The networks land with the distributed-PPO issue; today the
//! crate carries the build wiring (libtorch RUNPATH via `lpnav-build`) and a
//! test that the installed libtorch trains a small network on CPU
//! (`tests/libtorch.rs`).
