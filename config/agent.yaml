# SUGARL-DrQ hyperparameters (defaults of sugarl_ros.config.AgentConfig; edit a copy and pass it to load_config).
lr: 0.0001
batch_size: 256
gamma: 0.99
n_step: 3
tau: 0.01
feature_dim: 50
hidden_dim: 1024
std_start: 1.0          # exploration std, linear schedule over std_steps agent steps
std_end: 0.1
std_steps: 50000
std_clip: 0.3
shift_pad: 4            # random-shift augmentation
pvm_mode: stack         # stack | max | reproject | lstm | reproject_lstm
frame_stack: 3          # PVM memory length B (1: the no-PVM ablation)
lstm_hidden: 256
sugarl_reward: negative # negative (paper) | positive (naive ablation) | none (no r_sugarl)
beta: null              # null: per task (Lift 0.3, other robosuite tasks 0.2)
joint_learning: true    # false: separate TD targets for the motor and sensory critics
single_policy: false    # one head over concat(motor, sensory), env reward only
sensory_policy: learned # learned | fixed | random | raster
bf16: true              # bfloat16 autocast for updates (CPU AMX or CUDA)
channels_last: true
