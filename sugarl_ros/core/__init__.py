"""Pure modules: the camera contract and kinematics, agent, replay, PVM, configuration.

Nothing here imports rclpy or a ROS message package (a test checks it in a fresh interpreter), so the
learning core runs and is tested without ROS.
"""
