"""rosbag2 bags without ROS: writing (crash-safe), reading, repair."""
