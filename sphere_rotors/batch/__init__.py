"""Layer 5, many runs at once: the Dask engine, campaigns and batch validation."""
