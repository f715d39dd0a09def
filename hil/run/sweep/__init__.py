"""Sweeps: one scenario variant over thousands of parameter points, batched, on local cores or Dask."""
