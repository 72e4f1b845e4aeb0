"""rosbag2 reading, writing, replay and recovery; imports nothing else of the simulator."""
