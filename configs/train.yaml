# sugarl-launch configs/train.yaml: the paper's online algorithm with bags as the transport.
# Actor groups collect (lockstep, every step recorded; a bag is finished every episode), the trainer
# trains on the finished bags on the paper's schedule (one update per 2 agent steps after the
# warm-up) and announces each checkpoint, and every policy hot-reloads it before its next step.
#   sugarl-launch configs/train.yaml                          # one machine, until Ctrl-C
#   sugarl-launch configs/train.yaml --only actors            # on the actor hosts (same ROS domain) ...
#   sugarl-launch configs/train.yaml --only learner           # ... and the trainer on another
# Values follow the paper's Robosuite settings; on 2 CPU cores see configs/demo.yaml. The shared block
# reaches every node that declares its keys; a node's own value wins.
name: train
runs_dir: runs
actors: 1
seed: 0

shared:                     # given to every node that declares them (--set shared.KEY=VALUE changes it for all)
  task: Lift
  action_repeat: 2
  control_freq: 20.0
  camera_max_translation: 0.01
  camera_max_rotation_deg: 5.0
  pvm_mode: stack
  frame_stack: 3
  learning_starts: 8000
  update_every: 2
  batch_size: 256
  replay_size: 100000
  std_steps: 50000

nodes:
  - name: sim_bridge
    container: loop         # bridge, pvm and policy in one process: ~30% more steps/s (bench/loop.py)
    required: true
    respawn: true             # a crash restarts it, its sim clock and episode count going on (state_file)
    parameters:
      horizon: 500
      seed: "{seed}"
      state_file: "{run_dir}/{group}/bridge_state.json"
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
      checkpoint: "{run_dir}/checkpoints/acting.pt"  # acting weights, written and announced by the trainer every acting_every updates
      state_file: "{run_dir}/{group}/policy_state.json"
      min_command_subscribers: 2
      recorded_topic: recorder/recorded  # and answer a step only once the recorder has it
      max_due_updates: 100      # wait while the trainer is >100 updates behind the paper's schedule: overlapping
                                # while it keeps up (a GPU), alternating when it cannot (CPU; bench/train.py)
  - name: recorder
    required: true
    respawn: true
    parameters:
      bag_dir: "{run_dir}/bags/{group}"
      episodes_per_bag: 1       # the trainer sees each episode as soon as it ends
  - name: trainer
    role: learner
    required: true              # it ends the launch once max_updates are done
    respawn: true               # a crash resumes from its last checkpoint
    sim_time: false
    parameters:
      bag_dirs: ["{run_dir}/bags/*"]
      checkpoint_dir: "{run_dir}/checkpoints"
      watch: true
      checkpoint_every: 500
      max_updates: 46000        # 100k agent steps: (100000 - 8000) / 2
