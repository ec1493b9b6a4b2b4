"""Step f, stability: a pybullet simulation checks that the pieces stand and stay together."""
