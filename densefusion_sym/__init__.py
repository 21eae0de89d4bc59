"""densefusion_sym: the symmetry-aware DenseFusion-style 6D pose estimator."""
