# sugarl-launch configs/paper_lift.yaml: the paper's Robosuite Lift run (SUGARL-DrQ, appendix tables) on a
# GPU machine: 84x84, PVM stack of 3 frames, action repeat 2, batch 256, 100k agent steps, replay 100k,
# learning start 8,000, one update every 2 agent steps (46,000 updates), std 1.0 -> 0.1 over 50k steps.
# Expected run time, from this project's measured rates: collection ~30 agent steps/s through the graph
# (bench/loop.py, one group, bridge + pvm + policy composed) -> 100k steps in ~55 min; updates at batch
# 256 take 1.1-1.3 s in bf16 on a 2-core CPU with AVX512-BF16 (bench/update.py; ~0.6 s where it has
# AMX), and bench/train.py projects the whole run at 17.9 h on that CPU with the learner on it, so the
# run is bounded by the updates: on a GPU doing them >= 15/s it is collection-bound (~1 h; with
# `actors: 2` less). No GPU rate has been measured by this project yet: `make bench-gpu` there first.
# (It is configs/train.yaml with the learner on CUDA.)
# Actor groups collect (lockstep, every step recorded; a bag is finished every episode), the trainer
# trains on the finished bags on the paper's schedule (one update per 2 agent steps after the
# warm-up) and announces each checkpoint, and every policy hot-reloads it before its next step.
#   sugarl-launch configs/train.yaml                          # one machine, until Ctrl-C
#   sugarl-launch configs/train.yaml --only actors            # on the actor hosts (same ROS domain) ...
#   sugarl-launch configs/train.yaml --only learner           # ... and the trainer on another
# Values follow the paper's Robosuite settings; on 2 CPU cores see configs/demo.yaml. The shared block
# reaches every node that declares its keys; a node's own value wins.
name: paper_lift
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
    parameters:
      horizon: 500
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
      device: cuda
