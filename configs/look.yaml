# sugarl-launch configs/look.yaml: does the camera learn to look? SUGARL's mechanism in miniature, a
# diagnostic (not a paper setting): the arm moves at random and the env reward is off, so the only
# thing the camera can learn from is r_sugarl, and r_sugarl is high only where the camera sees the arm
# move well enough for the held-out inverse model to tell the motor action.
#   sugarl-launch configs/look.yaml                                   # collect + train, alternating
#   sugarl-eval runs/look/checkpoints/agent.pt --config configs/look.yaml --out runs/look/eval  # vs random, fixed, raster
#   sugarl-experiment configs/look.yaml --seeds 0 2 4 6 8 --out runs/look  # 5 seeds (group k runs seed + k), IQM + CIs
# The choices, and why:
#   motor_policy random, random_motor_values sign, random_motor_scale [1,0,1,0,0,0,0], random_motor_hold 2:
#     the arm moves at full scale (+-1) along world x and z, the image plane of sideview, each random
#     action held for 2 agent steps. Why (measured, bench/inverse_learnability.py and the notes there):
#     the OSC arm lags a step, moving 0.014 a_t + 0.007 a_t-1 m per agent step, so with a new action
#     every step half the steps move the gripper by ~half a pixel at 84x84; world y runs along the
#     sideview optical axis (a ~1% change of scale per step: its held-out error stayed at the blind
#     guess); rotation and gripper move the image by less than a pixel.
#   inverse_readout pool, inverse_lr 0.001: the inverse model reads each conv channel's mean and max
#     and learns at 10x the paper's rate: it generalises sooner on this little data (the bench).
#   inverse_frames difference: it reads o_t+1 and o_t+1 - o_t rather than the pair (the same
#     information; the motion is its own channels from the first convolution). On 69 recorded sweep
#     warm-up episodes (bench/inverse_learnability.py --warmup, 10 held out) its held-out error left the
#     blind guess by update 200 (0.89x) with 3,000 or 5,900 training transitions; the pair's stayed at
#     1.00x until update 500-600 with 3,000 and all 800 updates with 5,900: the gate that starts r_sugarl
#     opened late or never in the runs with the pair.
#   env_reward_weight 0: the camera is trained by beta * r_sugarl alone (beta 1).
#   start_yaw_deg 15, start_yaw_range_deg 45: each episode starts at a yaw drawn in [-30, 60] deg: from
#     right of sideview to the look-away view (60 deg, sugarl-eval's). The camera pans in place, and from
#     sideview the arm is already at the right edge of the image: it is in view from about -40 to +20 deg
#     (a montage of start frames), so about half the episodes show the arm from their first step (with
#     start views in [0, 60] only a quarter did, and the inverse model never beat the blind guess) and
#     the camera has to find the arm, not just stay put.
#   camera_pitch_min_deg 7.5, camera_pitch_max_deg 27.5: the camera tilts at most 10 deg from sideview's
#     17.5 deg down. With the full range (-45..85) the sensory actor drove the pitch to a limit in 24 of
#     the last 30 training episodes (sky or floor: the arm lost in every seed); here the choice that
#     matters is where to pan. sugarl-eval --config gives the evaluation's camera the same limits.
#   sugarl_reward information: what seeing adds over the blind guess (0 for a view the model cannot
#     read, and 0 for every view until the held-out error beats the blind guess).
#   learning_starts 3000, warmup_camera sweep (warmup_sweep_steps 30): each warm-up episode turns the
#     camera at one uniform random velocity for 0..30 steps, then holds the view it reached, so the
#     inverse model mostly sees the arm from many yaws without the camera's own motion in the pair (with
#     DrQ-v2's uniform warm-up camera the views wandered 100 deg and more, few frames showed the arm and
#     the inverse model memorised), while the critic sees turns toward and away from the arm from every
#     start view. With a camera held still through the warm-up (`still`), the critic had never seen a
#     sensory action when learning began, the actor drove the turn to its limit in whichever direction
#     the untrained slope said, and the camera spun (docs/results.md, look_still: 0.14 of the steps with
#     the arm in view from look-away, seeds 0 2 4, against 0.92 0.92 0.67 with the sweep).
#     std 1.0 -> 0.1 over 5,000 steps: ~0.46 when learning starts.
#   inverse_stabilise true, camera_max_translation 0.0001 (a pan-tilt camera): each pair's earlier frame
#     is turned into the later one's orientation, so once the camera moves (5 deg a step is ~9 px at
#     84x84, the arm's own motion 1-2 px) the pair still shows what the arm did; for a camera that only
#     turns the warp is exact.
#   sugarl_nstep once: r_sugarl of step t only, as the reference code (with the env reward off the sum
#     only rescales Q^s), and the update is ~25% cheaper (1.0 s against 1.33 s, bench/update.py sizes).
#   actors 2: two actor groups collect the 3,000 warm-up steps in half the time (the trainer's core is
#     idle until learning starts); afterwards the trainer's schedule (max_due_updates) paces both.
#   torch_threads 2 (trainer): once learning starts the actors wait for the trainer and need ~10% of a
#     core, so the trainer takes both: an update at these sizes 0.76 s against 1.05-1.26 s with one
#     thread (measured side by side, a 2-core AMD EPYC without AVX-512); collect + train 10-13 min per
#     seed there (the 23-25 min of the one-thread runs before were on a 2.0 GHz Xeon, not comparable).
#   gamma 0.95: turning 60 deg takes 12 steps; a horizon of ~20 steps lets the value of a view spread
#     within the ~1,000 updates a 2-core run affords (the paper's 0.99 is sized for 100k steps).
name: look
runs_dir: runs
actors: 2
seed: 0

shared:                     # given to every node that declares them (--set shared.KEY=VALUE changes it for all)
  task: Lift
  action_repeat: 2
  control_freq: 20.0
  camera_max_translation: 0.0001  # a pan-tilt camera: it turns (5 deg a step, the paper's) but stays put
  camera_max_rotation_deg: 5.0
  pvm_mode: stack
  frame_stack: 3
  learning_starts: 3000
  warmup_camera: sweep
  warmup_sweep_steps: 30
  update_every: 2
  batch_size: 64
  hidden_dim: 256
  replay_size: 20000
  std_steps: 5000
  gamma: 0.95
  motor_policy: random
  random_motor_values: sign
  random_motor_scale: [1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0]
  random_motor_hold: 2
  inverse_readout: pool
  inverse_frames: difference
  inverse_lr: 0.001
  inverse_stabilise: true
  env_reward_weight: 0.0
  sugarl_reward: information
  beta: 1.0
  sugarl_nstep: once

nodes:
  - name: sim_bridge
    container: loop
    required: true
    parameters:
      horizon: 200            # control steps: 100 agent steps per episode
      image_width: 84
      image_height: 84
      start_yaw_deg: 15.0     # each episode starts between -30 deg and the look-away view (60 deg)
      start_yaw_range_deg: 45.0
      camera_pitch_min_deg: 7.5     # a pan camera with a little tilt: sideview's pitch (17.5 deg down) +-10 deg
      camera_pitch_max_deg: 27.5
      publish_depth: false    # the stack PVM needs no depth
      seed: "{seed}"
  - name: pvm_node
    container: loop
    respawn: true
  - name: policy_node
    container: loop
    respawn: true
    respawn_delay: 0.5
    parameters:
      mode: train
      seed: "{seed}"
      checkpoint: "{run_dir}/checkpoints/acting.pt"
      state_file: "{run_dir}/{group}/policy_state.json"
      min_command_subscribers: 2
      recorded_topic: recorder/recorded  # and answer a step only once the recorder has it
      max_due_updates: 20     # collect while the trainer trains, waiting when it is 20 updates behind
  - name: recorder
    required: true
    respawn: true
    parameters:
      bag_dir: "{run_dir}/bags/{group}"
      episodes_per_bag: 1
      exclude: camera/depth
  - name: trainer
    role: learner
    required: true
    respawn: true
    sim_time: false
    parameters:
      bag_dirs: ["{run_dir}/bags/*"]
      checkpoint_dir: "{run_dir}/checkpoints"
      watch: true
      watch_period: 0.5
      checkpoint_every: 100
      acting_every: 20
      max_updates: 800
      torch_threads: 2        # both cores: the actors wait for the trainer after the warm-up
