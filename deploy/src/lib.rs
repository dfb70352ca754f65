//! Deploy runtime and telemetry: the planner-free 50 Hz control loop behind
//! a `Robot` interface (sim robot and the real-G1 seam), telemetry
//! publishing, live subscription and MCAP record/replay. Lands with the
//! deploy/telemetry issue; the crate is reserved in the workspace so the
//! layering is fixed from the start.
