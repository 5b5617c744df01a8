"""The physics check: the grasp simulated in MuJoCo."""
