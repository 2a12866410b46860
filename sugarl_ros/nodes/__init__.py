"""Node shells, one node class per file: each callback converts a message, makes one call into
`sugarl_ros.core`, and publishes. They import the ROS helpers (`sugarl_ros.ros`) and the core."""
