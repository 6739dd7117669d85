"""Learning: the vectorized envs, the policy network and PPO."""
