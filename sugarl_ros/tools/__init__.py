"""The commands a user runs (the top floor: they may use sim_bridge): sugarl-launch, sugarl-eval,
sugarl-experiment, sugarl-teleop, sugarl-topic, sugarl-bag, sugarl-export, the demo and the results."""
