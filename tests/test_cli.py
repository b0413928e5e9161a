"""The `ieds-gym simulate` command: outputs, summary keys, errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ieds_gym.cli import main


def test_simulate_writes_signals_summary_and_figures(tmp_path, capsys):
    out = tmp_path / "run"
    rc = main(["simulate", "--scenario", "condition1", "--duration", "0.5", "--out", str(out),
               "--quiet"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "Te peak-to-peak [N·m]" in text and "2.37" in text
    sig = np.load(out / "signals.npz")
    n = len(sig["t"])
    assert n == 5000 and np.allclose(np.diff(sig["t"]), 1e-4)
    for k in ("Te", "i_d", "i_q", "speed_rpm", "F_mesh1", "F_mesh2", "acc_m", "acc_1", "acc_2",
              "acc_3", "acc_4"):
        assert sig[k].shape == (n,), k
        assert np.all(np.isfinite(sig[k])), k
    assert sig["F_bearing"].shape == (n, 3, 3)
    summary = json.loads((out / "summary.json").read_text())
    for k in ("Te_mean", "Te_pp", "Te_ac_rms", "lines", "F_mesh1_mean", "F_mesh2_mean",
              "params", "scenario", "dt_s"):
        assert k in summary, k
    assert summary["lines"]["6f_s"]["freq_hz"] == pytest.approx(400.0)
    assert summary["Te_mean"] == pytest.approx(10.0, rel=0.01)
    assert summary["params"]["inverter"]["dc_error_a"] == pytest.approx(1.30)
    for png in ("te.png", "currents.png", "accelerations.png", "mesh_forces.png",
                "bearing_forces.png", "overview.png"):
        assert (out / png).stat().st_size > 5000, png


def test_simulate_operating_point_and_errors(tmp_path, capsys):
    rc = main(["simulate", "--scenario", "op", "--speed-rpm", "2000", "--torque-nm", "20",
               "--duration", "0.3", "--out", str(tmp_path / "op"), "--quiet", "--no-figures"])
    assert rc == 0
    s = json.loads((tmp_path / "op" / "summary.json").read_text())
    assert s["Te_mean"] == pytest.approx(20.0, rel=0.01)
    assert s["lines"]["f_s"]["freq_hz"] == pytest.approx(2000 * 4 / 60)
    rc = main(["simulate", "--scenario", "op", "--speed-rpm", "4775", "--torque-nm", "60",
               "--out", str(tmp_path / "bad"), "--quiet"])
    assert rc == 2
    assert "beyond the drive's voltage limit" in capsys.readouterr().err
    rc = main(["simulate", "--dt", "25e-6", "--out", str(tmp_path / "bad"), "--quiet"])
    assert rc == 2
    assert "outside the RK4 stability region" in capsys.readouterr().err


# ------------------------------------------------------------- the policy registry ---
def _extra_policies():
    from ieds_gym.evaluation.evaluator import PolicySpec, ZeroPolicy

    return [PolicySpec("my_zero", ZeroPolicy, kind="user", source="tests")]


def test_registry_lists_what_the_packages_register():
    from baselines.policies import CONTROLLER_NAMES
    from ieds_gym.evaluation import registry

    specs = registry.policies()
    kinds = [s.kind for s in specs]
    assert specs[0].name == "none" and kinds == sorted(kinds, key=registry.KIND_ORDER.index)
    assert [s.name for s in specs if s.kind == "classical"] == list(CONTROLLER_NAMES)
    agents = [s.name for s in specs if s.kind == "agent"]
    assert "ppo_torque_ripple" in agents and "ppo_torque_ripple_residual" in agents
    res = registry.get_policy("ppo_torque_ripple_residual").make()
    assert type(res.base).__name__ == "HCCPolicy"  # its base, asked from the registry
    assert registry.names(["classical"]) == list(CONTROLLER_NAMES)
    with pytest.raises(ValueError, match=r"unknown policy 'nope'; registered: \['ffhc'"):
        registry.get_policy("nope")


def _add_provider(monkeypatch, value: str) -> None:
    """Pretend an installed package declares ``value`` in the ``ieds_gym.policies`` group."""
    from importlib.metadata import EntryPoint

    from ieds_gym.evaluation import registry

    real = registry.entry_points

    def with_extra(group):
        eps = list(real(group=group))
        if group == registry.POLICIES:
            eps.append(EntryPoint("mine", value, group))
        return eps

    monkeypatch.setattr(registry, "entry_points", with_extra)


def test_a_package_registers_through_its_entry_point(monkeypatch):
    from ieds_gym.evaluation import registry

    _add_provider(monkeypatch, "tests.test_cli:_extra_policies")
    assert registry.get_policy("my_zero").source == "tests"
    assert registry.names()[-1] == "my_zero"  # kind "user" sorts last
    assert [s.name for s in registry.select(["qpmr"])] == ["none", "qpmr", "qpmr_ffhc"]
    monkeypatch.undo()
    _add_provider(monkeypatch, "tests.test_cli:no_such_function")
    with pytest.raises(ValueError, match="entry point 'mine' = 'tests.test_cli:no_such_function'"):
        registry.policies()


def test_cli_delegates_policies_and_training_to_the_registry(tmp_path, capsys):
    rc = main(["simulate", "--controller", "nope", "--out", str(tmp_path), "--quiet"])
    assert rc == 2
    assert "unknown policy 'nope'; registered: ['ffhc'" in capsys.readouterr().err
    rc = main(["train", "--config", str(tmp_path / "missing.toml")])  # the registered trainer
    assert rc == 2
    assert "does not exist" in capsys.readouterr().err
