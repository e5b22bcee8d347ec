"""core: what every package stands on — errors, the model, bodies and their separation geometry, exact motion,
degree-7 trajectories and the firmware memory layouts, and atomic file I/O. Imports nothing of the project."""
