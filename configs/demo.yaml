# sugarl-launch configs/demo.yaml: `make demo`'s collect -> train loop, sized for 2 CPU cores (~6 min).
# configs/train.yaml with smaller sizes; what changed and why:
#   64x64 images (84x84 in the paper): the convolutions cost ~1.7x less; the camera limits are the paper's.
#   100 agent steps per episode (horizon 200 control steps; 250 in the paper): more episodes, more resets seen.
#   batch 64, MLP width 256 (256 and 1024): ~3 updates/s on 2 cores instead of ~0.5.
#   warm-up 600 agent steps, then 800 updates at the paper's one update per 2 agent steps (2,200 steps):
#     `make demo` (this and configs/look.yaml) must fit 20 min with setup; 1,200 updates took 8.7 min here
#     and learned nothing of Lift either (evaluation return 0.03, as for the random and fixed views).
#   the std schedule 1.0 -> 0.1 reaches its floor half way (1,100 steps), as the paper's 50k of 100k does.
#   alternating collect and train (max_due_updates 0): on 2 cores overlapping starves the trainer
#   (bench/train.py: 0.02 updates per agent step instead of 0.5).
name: demo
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
  learning_starts: 600
  update_every: 2
  batch_size: 64
  hidden_dim: 256
  replay_size: 20000
  std_steps: 1100
  inverse_readout: pool      # the inverse model generalises sooner on little data (bench/inverse_learnability.py)
  inverse_lr: 0.001

nodes:
  - name: sim_bridge
    container: loop         # bridge, pvm and policy in one process: ~30% more steps/s (bench/loop.py)
    required: true
    parameters:
      horizon: 200
      image_width: 64
      image_height: 64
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
      max_due_updates: 0
  - name: recorder
    required: true
    respawn: true
    parameters:
      bag_dir: "{run_dir}/bags/{group}"
      episodes_per_bag: 1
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
      max_updates: 800
