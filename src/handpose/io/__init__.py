"""Reading and writing: scene files, JSON and summaries, 3-D views, posture maps."""
