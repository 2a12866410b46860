# sugarl-sweep --config configs/sweeps/atari_paper.yaml [--address auto]: the paper's Atari protocol (Table 1
# and its appendix): SUGARL-DQN with absolute cells against the single policy, a random view and a raster scan,
# and DQN on the whole frame (the normaliser), on the 26 games at fovea 20, 30 and 50, 5 seeds, 1M agent steps,
# the paper profile. The "rel" rows are the same grid with `sensory_mode: relative` and `methods: [sugarl]`.
# 26 x 5 methods x 3 x 5 = 1,950 trials; on one AVX512-BF16 core about 4.4 h a SUGARL-DQN trial in ours (fp32 in
# the paper profile: longer; README "Speed"): a cluster's job. The storage must be a path every node mounts.
suite: atari
games: [alien, amidar, assault, asterix, bank_heist, battle_zone, boxing, breakout, chopper_command, crazy_climber,
        demon_attack, freeway, frostbite, gopher, hero, jamesbond, kangaroo, krull, kung_fu_master, ms_pacman, pong,
        private_eye, qbert, road_runner, seaquest, up_n_down]
methods: [sugarl, single, random, raster, dqn_full]
fovea: [20, 30, 50]
seeds: [0, 1, 2, 3, 4]
steps: 1000000
profile: paper
sensory_mode: absolute
periphery: 0
cpus_per_trial: 1
memory_per_trial: 6.0   # GB: the paper profile's replay holds 100k steps of 4 84x84 crops (2.8 GB) beside torch
storage: runs/atari
