"""mapf: the planners (SMT-CBS^R, prioritized SIPP), their decision diagrams and lattice roadmaps, and exact
schedule validation."""
