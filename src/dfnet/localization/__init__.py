"""Localization at test time, below training and evaluation: direct matching (L_dm and its photometric
counterpart), iterative pose refinement against NeRF-H, and localizing image files with a run."""
