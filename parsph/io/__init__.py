"""HDF5 output: time series, particle snapshots. Written by rank 0 of the run."""
