//! Deploy runtime and telemetry: 50 Hz control loop, robot interface, live subscription, MCAP
