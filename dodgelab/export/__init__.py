"""Exports at the edge: TUM trajectories (``tum``), Rerun and MCAP outputs."""
