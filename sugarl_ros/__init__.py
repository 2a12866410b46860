"""sugarl_ros: SUGARL active-vision reinforcement learning on ROS 2."""
