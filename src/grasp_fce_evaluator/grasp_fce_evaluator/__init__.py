"""Hierarchical fuzzy comprehensive evaluation (improved FCE, relative factor set) and the existing-FCE baseline, ranking grasp targets."""
