"""Classical harmonic current controllers (QPMR, FFHC) as policies over the env observation.

* :mod:`baselines.policies` -- :class:`~baselines.policies.HCCPolicy` and
  :func:`~baselines.policies.make_policy`: SB3-style ``predict`` over the observation, batched;
* :mod:`baselines.gains` -- frozen gain dataclasses designed from ``IEDSParams``, the presets
  (``qpmr``, ``ffhc``, ``qpmr_ffhc``, ``qpmr_ffhc_tuned``, ``speed_resonant``);
* :mod:`baselines.loop_model` -- small-signal model of the current and speed paths (phase
  leads), checked against injection on the simulator;
* :mod:`baselines.hcc_policy_kernel` -- the one numba kernel every policy runs;
* :mod:`baselines.hcc_kernels`, :mod:`baselines.fuzzy` -- resonant terms, observer, PI, blend,
  the Table 9 fuzzy controller;
* :mod:`baselines.run` -- ``run_with_controller`` for ``ieds-gym simulate --controller`` (a
  policy designed for the scenario's drive, run by the one rollout,
  :func:`ieds_gym.analysis.simulate.run_with_policy`);
* :mod:`baselines.evaluate`, :mod:`baselines.tune` -- figures against the uncompensated drive,
  the calibration and the tuning searches.

``baselines`` sits on top of ``ieds_gym`` and never imports ``agents``.
"""
