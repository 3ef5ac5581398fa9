"""Learning: the one recurrent Q-learner (DQN..ADDRQN), replay, trainer, checkpoints."""
