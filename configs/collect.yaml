# sugarl-launch configs/collect.yaml: actor groups (bridge + pvm + policy + recorder) in lockstep,
# every step recorded into runs/collect/bags/<group>/. The shared block reaches every node that declares
# its keys. The policy explores as DrQ-v2 does (uniform random actions during the warm-up); give it a
# checkpoint to collect with a trained agent.
#   sugarl-launch configs/collect.yaml                       # one group, until Ctrl-C
#   sugarl-launch configs/collect.yaml --set actors=2 --set nodes.recorder.parameters.max_episodes=4
# The bridge, pvm and policy of a group share one process (container: loop; their topics and messages
# are the same); the policy's respawn then waits for a process of its own:
#   sugarl-launch configs/collect.yaml --set nodes.policy_node.container=      # policy in its own process
name: collect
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

nodes:
  - name: sim_bridge
    container: loop         # bridge, pvm and policy in one process: ~30% more steps/s (bench/loop.py)
    required: true
    respawn: true             # a crash restarts it, its sim clock and episode count going on (state_file)
    parameters:
      horizon: 500            # control steps: 250 agent steps per episode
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
      state_file: "{run_dir}/{group}/policy_state.json"
      min_command_subscribers: 2    # the bridge and the recorder: no step goes unrecorded
      recorded_topic: recorder/recorded  # and answer a step only once the recorder has it
  - name: recorder
    required: true            # it ends the launch once max_episodes are recorded (exit 0) ...
    respawn: true             # ... and is restarted when it crashes (it salvages its unfinished bag)
    parameters:
      bag_dir: "{run_dir}/bags/{group}"
      episodes_per_bag: 5
      max_episodes: 0         # 0: record until Ctrl-C
