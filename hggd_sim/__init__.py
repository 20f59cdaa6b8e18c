"""hggd-sim: a MuJoCo benchmark for 6-DoF grasp detection in clutter."""

__version__ = "0.1.0"
