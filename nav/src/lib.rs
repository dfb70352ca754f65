//! Navigation logic without physics (commands, safety filter, rewards, metrics, proxy body): lands with the G1-world issue.
