"""robot_sim_node's ROS glue, one idea per module: parameters, messages, frame publishing, stale frames."""
