//! Actor process: steps batched envs, publishes trajectories and demos over Zenoh
