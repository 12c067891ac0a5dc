"""Paper reproductions in the batch simulator: control/ plus numpy, matplotlib (Agg) and rich; no processes."""
