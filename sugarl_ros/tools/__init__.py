"""Tools a user runs: teleop, the demo (and the launcher to come)."""
