//! PPO learner and BC distiller processes: subscribe to every actor,
//! assemble batches, train with tch, checkpoint, and broadcast versioned
//! weights. Lands with the distributed-PPO and distillation issues; the
//! crate is reserved in the workspace so the layering is fixed from the start.
