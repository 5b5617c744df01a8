"""Robot hands: descriptions and models, clearance, inverse kinematics, joint torques."""
