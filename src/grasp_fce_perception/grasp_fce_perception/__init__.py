"""Stereo perception of stacked fruit clusters: per-cluster grasp factors from left/right images with OpenCV."""
