# sugarl-launch configs/atari_boxing.yaml: SUGARL-DQN on Boxing through ROS 2, the paper's Atari setting.
# The bridge runs the game behind a 50x50 foveal crop (backend atari, 4x4 grid of crop positions, no
# periphery), the pvm node fuses the canvases (ours: the last 4 side by side), the policy answers each
# step with a game action and a grid cell (camera/cell), the recorder writes a bag per game, and the
# trainer learns SUGARL-DQN from the finished bags on the paper's schedule (one update per 4 agent
# steps, target copy every 1,000) and announces the acting weights, which every policy hot-reloads
# before its next step.
#   sugarl-launch configs/atari_boxing.yaml                   # one machine, until Ctrl-C or max_updates
#   sugarl-launch configs/atari_boxing.yaml --set shared.atari_game=breakout   # another game, for every node
#   sugarl-launch configs/atari_boxing.yaml --set profile=paper   # the paper's observation, start, scoring, numerics
# The schedule is the paper's appendix table (1M agent steps: 8-11 h of updates a run on one AVX2 core, README; see
# `sugarl-atari` for the same agent without ROS); `profile` chooses the switches where the project differs
# from the paper (README, "Atari profiles"): ours or paper.
name: atari_boxing
runs_dir: runs
actors: 1
seed: 0
profile: ours                 # its switches go to the shared block (atari_frame_history, dqn_pvm_mode, ...)

shared:                       # given to every node that declares them: the bridge, the policy and the trainer agree
  backend: atari
  atari_game: boxing          # the game and the view
  atari_fovea: 50             # the paper: 20, 30, 50
  atari_periphery: 0          # the paper's periphery: 20
  atari_sensory_mode: absolute
  atari_cells: 4
  agent_family: dqn           # SUGARL-DQN for the policies and the trainer (one source for the schedule)
  dqn_learning_starts: 80000
  dqn_update_every: 4
  dqn_target_update: 1000
  dqn_batch_size: 32
  dqn_replay_size: 100000
  dqn_eps_steps: 100000

nodes:
  - name: sim_bridge
    container: loop           # bridge, pvm and policy in one process
    required: true
    respawn: true             # a crash restarts it, its clock and episode count going on (state_file)
    parameters:
      seed: "{seed}"
      state_file: "{run_dir}/{group}/bridge_state.json"
  - name: pvm_node
    container: loop
    respawn: true
    parameters:
      pvm_mode: "{shared.dqn_pvm_mode}"        # the profile's PVM, as the agent's
      frame_stack: "{shared.dqn_frame_stack}"
  - name: policy_node
    container: loop
    respawn: true
    respawn_delay: 0.5
    parameters:
      mode: train
      seed: "{seed}"
      checkpoint: "{run_dir}/checkpoints/acting.pt"  # the Q network, written and announced by the trainer every acting_every updates
      state_file: "{run_dir}/{group}/policy_state.json"
      min_command_subscribers: 2
      recorded_topic: recorder/recorded  # answer a step only once the recorder has it
      max_due_updates: 100    # wait while the trainer is >100 updates behind the paper's schedule
  - name: recorder
    required: true
    respawn: true
    parameters:
      bag_dir: "{run_dir}/bags/{group}"
      episodes_per_bag: 1     # the trainer sees each game (each life, in games with lives) as soon as it ends
      exclude: camera/depth,camera/camera_info   # a screen: no depth, no camera model
  - name: trainer
    role: learner
    required: true            # it ends the launch once max_updates are done
    respawn: true             # a crash resumes from its last checkpoint
    sim_time: false
    parameters:
      bag_dirs: ["{run_dir}/bags/*"]
      checkpoint_dir: "{run_dir}/checkpoints"
      watch: true
      checkpoint_every: 2500  # updates (10k agent steps)
      acting_every: 250       # updates (1,000 agent steps: the target network's period)
      max_updates: 249992     # 1M agent steps: (1000000 - 32) // 4
