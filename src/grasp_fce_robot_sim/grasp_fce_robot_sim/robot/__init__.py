"""The simulated 4-R(2-SS) robot: configuration, kinematics, trajectories, grasp outcomes and the conveyor cycle."""
