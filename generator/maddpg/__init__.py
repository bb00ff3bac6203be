"""MADDPG teams: networks, learner, replay, augmentation, training, and the trained team."""
