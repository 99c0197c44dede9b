"""The Franka Panda: its description files (example-robot-data) and kinematics (pinocchio)."""
