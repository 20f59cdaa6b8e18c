"""The UR5e + Robotiq 2F-85: Menagerie resolution, model assembly, IK, execution."""
