"""ROS helpers: message conversion, QoS, the sim client and graph runner. They import rclpy and the
pure modules of `sugarl_ros.core`; node shells and tools import them, never the other way round."""
