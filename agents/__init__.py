"""PPO agents: SB3 adapter, action wrappers, training, shipped models."""
