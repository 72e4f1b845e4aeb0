"""Simulated sorting line: 4-R(2-SS) parallel robot, conveyor cycle, world of stacked clusters
with stereo rendering, rosbag2 record and replay."""
