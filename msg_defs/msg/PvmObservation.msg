# Peripheral visual memory (PVM) observation: the fused recent frames the
# policy acts on.

# stamp: the stamp of the newest frame; frame_id: the camera optical frame of
# the newest frame (active_camera_optical_frame).
std_msgs/Header header

# Fusion mode: "stack", "max", "reproject" or "lstm".
string mode
# Memory length B (number of recent frames fused).
uint32 num_frames

# Output frames of the fusion, oldest first, each rgb8 like camera/image_raw:
# B frames for stack/reproject/lstm (zero-filled slots at an episode start),
# one frame for max.
sensor_msgs/Image[] frames
# For each of the B source frames (oldest first): whether it holds a real frame
# of the current episode (false: zero-filled).
bool[] valid
# Camera pose (optical frame in world) of each of the B source frames, oldest
# first.
geometry_msgs/Pose[] poses
# Stamp of each of the B source frames, oldest first.
builtin_interfaces/Time[] stamps
