"""Layer 4, many runs at once: the Dask engine, campaigns and batch validation."""
