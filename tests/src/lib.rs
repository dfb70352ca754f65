//! Integration tests that drive real processes, Zenoh sessions, MuJoCo and libtorch
