"""The simulated world: stacked clusters, their settling, the stereo renderer and the ground truth."""
