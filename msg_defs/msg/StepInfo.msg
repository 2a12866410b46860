# Outcome of the agent step that produced the observation with the same stamp.

# stamp: sim time of the observation (equal to the camera/* stamps of the step).
# frame_id: unused.
std_msgs/Header header

# Episode counter of the bridge (first episode is 0; +1 at every reset).
uint32 episode_id
# Agent step index inside the episode: 0 for the first observation after a
# reset, k after the k-th step.
uint32 step
# Env (task) reward summed over the action_repeat simulator steps of the step
# just taken; 0 for the first observation of an episode.
float64 reward
# The task reached a terminal state (a true end: do not bootstrap).
bool terminated
# The episode was cut by the time limit (horizon): bootstrap from this obs.
bool truncated
# The task's success criterion holds at this observation.
bool success

# Motor action as actually applied (after clipping to [-1, 1]); empty for the
# first observation of an episode.
float32[] motor_action
# Camera motion as actually applied during the step, normalised by the per-step
# limits (after clamping to limits, workspace box and pitch range), in the
# camera body frame (REP-103): [x forward, y left, z up, yaw, pitch], each in
# [-1, 1]. Zeros for the first observation of an episode.
float32[5] sensory_action
# The same motion in physical units: metres along x, y, z and radians of yaw and
# pitch.
float64[5] camera_delta

# Cumulative counters of rejected input since the bridge started.
# Motor commands rejected outright (wrong length, NaN/inf, stale stamp).
uint32 rejected_motor_commands
# Motor commands applied with out-of-range values clipped to [-1, 1].
uint32 clipped_motor_commands
# Twist messages rejected (NaN/inf or non-zero roll angular.x).
uint32 rejected_cmd_vel
