"""Simulated 4-R(2-SS) parallel robot, conveyor sorting cycle, simulated world of stacked clusters with stereo rendering, rosbag2 record and replay."""
