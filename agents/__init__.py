"""PPO agents for ieds-gym: training, action parameterisations, the shipped-policy format.

* :mod:`agents.sb3_vec_env`: the batched env as a stable-baselines3 ``VecEnv``;
* :mod:`agents.wrappers`: the residual mode (a base policy plus the agent's correction) and
  :class:`~agents.wrappers.ResidualPolicy`; the harmonic mode is the env's
  ``action_mode="harmonic"``;
* :mod:`agents.config`: versioned TOML training configs per env id (``agents/configs``);
* :mod:`agents.train`: ``ieds-gym train`` (PPO, progress bar, TensorBoard, evaluation,
  checkpoints, VecNormalize statistics, run manifest);
* :mod:`agents.policy_io`: export a PPO actor to plain arrays + JSON and load it into a
  batched ``predict`` without pickle (``agents/models`` holds the shipped agents).

This package never imports ``baselines`` (nor the other way round): a residual agent gets its
base policy passed in by the caller.
"""
