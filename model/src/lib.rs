//! tch networks shared by actor, learner and deploy: backbone actor-critic, GRU planner, normaliser
