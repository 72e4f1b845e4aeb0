"""Hierarchical fuzzy comprehensive evaluation (improved FCE, relative factor set) and the
existing-FCE baseline, ranking grasp targets. The modules other than evaluator_node are pure
(no rclpy), so the method runs and is tested without ROS."""
