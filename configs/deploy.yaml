# sugarl-launch configs/deploy.yaml: a trained SUGARL-DrQ policy on a real (or another simulator's) camera.
#   sugarl-launch configs/deploy.yaml --set checkpoint=runs/look/checkpoints/agent.pt \
#       --set image_topic=/my_camera/image_raw --set output=float64_array --set joint_state_topic=/my_head/joint_states
#   ... then arm it: a std_srvs/SetBool call of true on /actor_0/enable (README, "On a real camera")
# The bridge's place is taken by the camera adapter: at rate_hz it publishes the newest camera image,
# cropped and resized to the checkpoint's input, with a pose and a step_info (reward 0), under /actor_0;
# the pvm node fuses it as in training, the policy answers each set once (greedy), and the command output
# turns its camera Twist into commands for the head: starting disarmed, safe (0 velocity or the held
# position) while disarmed, when images go stale or when the policy stops answering.
# The choices, and why:
#   one process (container deploy): image in -> command out without a DDS hop between the stages
#     (bench/deploy.py measures it).
#   rate_hz 10: the agent was trained at 0.1 s a step (action_repeat 2 at 20 Hz), so a full-scale action
#     turns the camera by the step limit (camera_max_rotation_deg) per 0.1 s, as in training.
#   camera_max_rotation_deg 5, camera_max_translation 0.0001: configs/look.yaml's camera (a pan-tilt unit
#     turns but does not translate); give the limits the checkpoint was trained with.
#   pvm_mode stack, frame_stack 3: look.yaml's; the policy refuses a checkpoint trained otherwise.
#   record false: --set record=true adds a recorder (bags readable by sugarl-bag and sugarl-export).
name: deploy
runs_dir: runs
actors: 1
seed: 0

shared:                     # given to every node that declares them (--set NAME=VALUE changes one for all)
  checkpoint: ""            # the SUGARL-DrQ checkpoint to act with (sugarl-eval's kind): required
  image_topic: /image_raw   # the camera driver's sensor_msgs/Image
  output: float64_array     # twist | float64_array | joint_trajectory (the head's controller)
  joint_state_topic: /joint_states   # the head's sensor_msgs/JointState (ros2_control's joint_state_broadcaster):
                                     # a position output sends nothing until the first one tells it where the
                                     # head is (or nodes.command_output.parameters.initial_position is given);
                                     # pose_source joints reads the camera's pose from it
  rate_hz: 10.0
  stale_after_s: 0.5
  image_width: 84
  image_height: 84
  pvm_mode: stack
  frame_stack: 3
  camera_max_rotation_deg: 5.0
  camera_max_translation: 0.0001
  record: false

nodes:
  - name: camera_adapter
    container: deploy
    required: true
    sim_time: false         # wall time: a camera driver publishes no /clock
    parameters:
      pose_source: fixed    # joints: from the head's JointState (joint_state_topic, pan_joint, tilt_joint, mount_*)
  - name: pvm_node
    container: deploy
    sim_time: false
  - name: policy_node
    container: deploy
    sim_time: false
    parameters:
      mode: deploy
      min_command_subscribers: 0   # no bridge: nobody steps on motor/command
      motor_topic: ""              # a camera-only rig has no arm to command
      watch_checkpoint: false
  - name: command_output
    container: deploy
    sim_time: false
    parameters:
      armed_at_start: false
  - name: recorder
    enabled: "{shared.record}"
    sim_time: false
    parameters:
      bag_dir: "{run_dir}/bags/{group}"
      episodes_per_bag: 1
      exclude: camera/depth,camera/camera_info,motor/command   # what the adapter sends without a depth or info source
