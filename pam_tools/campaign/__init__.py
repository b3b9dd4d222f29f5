"""pam-campaign: many runs from one spec (grids, perturbations, gain searches), on Dask or in-process."""
