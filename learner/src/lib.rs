//! PPO learner and BC distiller processes: ingest over Zenoh, train, broadcast weights
