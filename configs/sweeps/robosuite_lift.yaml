# sugarl-sweep --config configs/sweeps/robosuite_lift.yaml [--address auto]: the paper's Lift row for SUGARL-DrQ
# (its Robosuite table: stack PVM, 100k agent steps, 3 seeds, the IQM of the return over 30 evaluations, here 10
# episodes a seed from Robosuite's sideview and from the look-away view, 500 control steps each). One trial is
# configs/paper_lift.yaml for one seed through sugarl-experiment (collect -> train -> evaluate) in a ROS domain
# of its own. A paper-size SUGARL-DrQ update needs a GPU (README "Speed": at least 0.9 s on a 2-core CPU), so
# this is a GPU cluster's job; the storage must be a path every node mounts. The table's other tasks, views and
# baselines are issue 34's.
suite: robosuite
configs: [configs/paper_lift.yaml]
seeds: [0, 1, 2]
eval_episodes: 10
horizon: 500
cpus_per_trial: 4
gpus_per_trial: 1
memory_per_trial: 16.0   # GB: 100k 84x84 RGB transitions in the replay (2.1 GB) and the bags' reader beside torch
timeout: 172800          # s a trial's collect + train may take (48 h; the default, 2 h, is a CPU demo's)
storage: runs/robosuite  # on a cluster: --storage /a/path/every/node/mounts
