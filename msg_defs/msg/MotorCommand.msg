# Motor (arm) action for one agent step, answering one observation.

# stamp: the header.stamp of the observation (camera/image_raw, sim/step_info)
# this command answers; in lockstep the bridge applies only a command whose
# stamp equals that of the observation it last published.
# frame_id: unused (may be empty).
std_msgs/Header header

# Normalised motor action, one entry per motor dimension of the env
# (7 for Panda with OSC_POSE: dx, dy, dz, droll, dpitch, dyaw, gripper).
# Every entry must be finite and in [-1, 1]; the bridge rejects a command of
# the wrong length or with NaN/inf and clips (and counts) out-of-range values.
float32[] action
