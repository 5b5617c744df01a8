"""The paper's model: contacts and their frames, the grasp matrix, the optimal posture."""
