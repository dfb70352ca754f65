//! The G1 world: batched MuJoCo envs, ToF raycasts, commands, safety filter, rewards, metrics, proxy body
