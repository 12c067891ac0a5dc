"""Figures computed from a run's records: estimation and target errors, the vehicles' velocity-loop lag, camera
coverage of the graph, and the run plots. May import control and numpy/scipy/matplotlib; no processes."""
