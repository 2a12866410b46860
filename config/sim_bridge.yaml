# sim_bridge parameters (ROS params-file format): sim_bridge --params-file config/sim_bridge.yaml
sim_bridge:
  ros__parameters:
    task: Lift              # any single-arm robosuite task
    robot: Panda
    controller: OSC_POSE
    image_width: 84
    image_height: 84
    action_repeat: 2        # simulator control steps per agent step
    control_freq: 20.0      # Hz of the simulator controller
    horizon: 500            # simulator control steps per episode
    seed: 0                 # seed of the first episode (-1: unseeded)
    mode: lockstep          # lockstep | free_run
    auto_reset: true        # start the next episode right after a terminal observation
    publish_depth: true
    cmd_timeout: 0.5        # free_run: commands older than this (s) count as zero
    camera_max_translation: 0.01    # m per agent step along each body axis
    camera_max_rotation_deg: 5.0    # deg per agent step in yaw and in pitch
    workspace_min: [-0.8, -1.6, 0.9]
    workspace_max: [0.8, 1.6, 1.9]
    pitch_min_deg: -45.0    # positive pitch looks down (REP-103, about body +y)
    pitch_max_deg: 85.0
    render_shadows: false
    render_reflections: false
    render_skybox: false
    render_msaa: false
