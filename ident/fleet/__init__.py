"""Fleets: one fit per robot and date from a manifest, on Dask, and the fleet report."""
