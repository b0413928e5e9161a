"""Training faults: a run killed with SIGKILL resumes from its checkpoint (``ieds-gym train
--resume``), a corrupted checkpoint is reported and the previous one used, and a checkpoint
restores exactly what it saved."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from agents.config import load_config
from agents.policy_io import load_policy
from agents.train import (
    CHECKPOINTS,
    build_model,
    latest_checkpoint,
    make_training_env,
    run_train,
    save_checkpoint,
)

from .test_agents_train import TINY, _args

ROOT = Path(__file__).resolve().parents[1]


def _config(tmp_path: Path, total: int = 2000, checkpoint_freq: int = 32) -> Path:
    p = tmp_path / "TorqueRipple-v1.toml"
    text = TINY.format(residual="enabled = false").replace(
        "total_timesteps = 1000", f"total_timesteps = {total}").replace(
        "checkpoint_freq = 32", f"checkpoint_freq = {checkpoint_freq}").replace(
        'max_voltage = 2.0', 'max_voltage = 2.0\nscenario = "condition1"')
    p.write_text(text)
    return p


class Crash(RuntimeError):
    """Stands for a crash in the middle of training."""


def _crash_after(steps: int):
    from stable_baselines3.common.callbacks import BaseCallback

    class CrashAfter(BaseCallback):
        def _on_step(self) -> bool:
            if self.model.num_timesteps >= steps:
                raise Crash(f"crash at {self.model.num_timesteps}")
            return True

    return CrashAfter()


def test_checkpoint_restores_weights_optimiser_counters_statistics_and_rngs(tmp_path):
    import torch as th

    cfg = load_config(_config(tmp_path))
    venv = make_training_env(cfg, 2)
    venv.seed(0)
    model = build_model(cfg, venv, seed=0)
    model.learn(48)
    path = save_checkpoint(model, tmp_path / CHECKPOINTS, wall_time_s=1.5)
    saved = {k: v.clone() for k, v in model.policy.state_dict().items()}
    opt = model.policy.optimizer.state_dict()
    rms = (model.get_vec_normalize_env().obs_rms.mean.copy(),
           model.get_vec_normalize_env().ret_rms.var)
    rng = (th.get_rng_state().clone(), np.random.get_state()[1].copy())  # noqa: NPY002
    draw = (th.rand(3), np.random.rand(3))  # what the next draws are after the checkpoint  # noqa: NPY002

    fresh = build_model(cfg, make_training_env(cfg, 2), seed=99)
    rec = latest_checkpoint(tmp_path / CHECKPOINTS, fresh)
    assert rec["path"] == str(path) and rec["wall_time_s"] == 1.5
    assert fresh.num_timesteps == 48 and fresh._n_updates == model._n_updates > 0
    for k, v in fresh.policy.state_dict().items():
        assert th.equal(v, saved[k]), k
    fopt = fresh.policy.optimizer.state_dict()
    assert fopt["state"].keys() == opt["state"].keys()
    for k, st in opt["state"].items():
        assert all(th.equal(st[n], fopt["state"][k][n]) for n in st), k
    vn = fresh.get_vec_normalize_env()
    np.testing.assert_array_equal(vn.obs_rms.mean, rms[0])
    assert vn.ret_rms.var == rms[1]
    assert th.equal(th.get_rng_state(), rng[0])
    np.testing.assert_array_equal(np.random.get_state()[1], rng[1])  # noqa: NPY002
    assert th.equal(th.rand(3), draw[0]) and np.array_equal(np.random.rand(3), draw[1])  # noqa: NPY002


def test_corrupted_checkpoint_is_reported_and_the_previous_one_used(tmp_path, capsys):
    from agents.config import load_config as load
    from agents.train import train

    cfg_path = _config(tmp_path, total=256, checkpoint_freq=32)
    out = tmp_path / "run"
    with pytest.raises(Crash):
        train(load(cfg_path), out, seed=2, progress_bar=False, tensorboard=False,
              callbacks=[_crash_after(100)], final_eval=False)
    m = json.loads((out / "manifest.json").read_text())
    assert m["status"] == "running"
    ckpts = sorted((out / CHECKPOINTS).glob("ppo_*_steps.json"),
                   key=lambda p: int(p.name.split("_")[1]))
    assert [int(p.name.split("_")[1]) for p in ckpts] == [32, 64, 96]
    newest = out / CHECKPOINTS / "ppo_96_steps.zip"
    newest.write_bytes(newest.read_bytes()[:100])  # truncated, as by a crash mid-write
    assert run_train(_args("--resume", str(out), "--no-progress")) == 0
    err = capsys.readouterr().err
    assert f"checkpoint {out / CHECKPOINTS / 'ppo_96_steps.json'} is not usable" in err
    assert "ppo_96_steps.zip does not match the sha256" in err
    m = json.loads((out / "manifest.json").read_text())
    assert m["status"] == "finished" and m["timesteps_done"] == 256
    assert [i["at_timesteps"] for i in m["interruptions"]] == [64]
    assert m["interruptions"][0]["from_checkpoint"] == "checkpoints/ppo_64_steps.json"
    load_policy(out / "policy")
    # a finished run is not resumed; nothing usable is a clear error
    assert run_train(_args("--resume", str(out))) == 2
    assert "finished at 256 steps; nothing to resume" in capsys.readouterr().err
    for p in (out / CHECKPOINTS).glob("*.zip"):
        p.write_bytes(b"")
    m["status"] = "running"
    (out / "manifest.json").write_text(json.dumps(m))
    assert run_train(_args("--resume", str(out))) == 2
    assert f"no usable checkpoint in {out / CHECKPOINTS}" in capsys.readouterr().err
    assert run_train(_args("--resume", str(out), "--seed", "3")) == 2
    assert "drop --seed" in capsys.readouterr().err
    assert run_train(_args("--resume", str(tmp_path / "nothing"))) == 2
    assert "cannot be read" in capsys.readouterr().err


def test_evaluations_are_replaced_atomically_and_a_broken_file_does_not_stop_a_resume(
        tmp_path, capsys, monkeypatch):
    """A kill while SB3 writes the evaluations leaves the previous complete file (SB3 writes a
    partial file that is renamed over it); a file left truncated by an older run is reported
    on resume, which goes on without the earlier evaluations."""
    from agents.config import load_config as load
    from agents.train import AtomicEvalCallback, train

    cfg_path = _config(tmp_path, total=256, checkpoint_freq=32)
    out = tmp_path / "run"
    with pytest.raises(Crash):
        train(load(cfg_path), out, seed=2, progress_bar=False, tensorboard=False,
              callbacks=[_crash_after(100)], final_eval=False)
    evals = out / "eval" / "evaluations.npz"
    with np.load(evals) as d:
        assert list(d["timesteps"]) == list(range(16, 97, 16))  # eval_freq 16 env steps
    assert not list((out / "eval").glob("*partial*"))
    # SB3 never writes the file that is read back: a kill in its second np.savez hits the
    # partial file, and the first evaluation's complete file stays
    written = []
    real = np.savez

    def dying_savez(file, *a, **kw):  # numpy's own savez: the export's calls pass through
        if not (isinstance(file, str) and "evaluations" in file):
            return real(file, *a, **kw)
        written.append(file)
        if len(written) == 1:
            return real(file, *a, **kw)
        Path(str(file) + ".npz").write_bytes(b"PK\x03\x04 half a zip")
        raise Crash("killed while writing")

    import stable_baselines3.common.callbacks as sb3_callbacks

    monkeypatch.setattr(sb3_callbacks.np, "savez", dying_savez)
    with pytest.raises(Crash, match="killed while writing"):
        train(load(cfg_path), tmp_path / "run2", seed=2, progress_bar=False,
              tensorboard=False, final_eval=False)
    monkeypatch.setattr(sb3_callbacks.np, "savez", real)
    assert len(written) == 2 and all(w.endswith("evaluations.partial") for w in written)
    with np.load(tmp_path / "run2" / "eval" / "evaluations.npz") as d:
        assert list(d["timesteps"]) == [16]
    assert issubclass(AtomicEvalCallback, sb3_callbacks.EvalCallback)
    before = evals.read_bytes()
    # a truncated file from a run before the fix: reported, and the resume finishes
    evals.write_bytes(before[:40])
    assert run_train(_args("--resume", str(out), "--no-progress")) == 0
    err = capsys.readouterr().err
    assert f"warning: {evals} cannot be read" in err and "not restored" in err
    m = json.loads((out / "manifest.json").read_text())
    assert m["status"] == "finished" and m["timesteps_done"] == 256
    at = m["interruptions"][0]["at_timesteps"]
    with np.load(evals) as d:  # the evaluations after the resume, intact
        assert list(d["timesteps"]) == list(range(at + 16, 257, 16))


@pytest.mark.slow
def test_sigkill_after_the_first_checkpoint_then_resume(tmp_path):
    """A run killed with SIGKILL after its first checkpoint, resumed, finishes; its export
    loads; with the same seed it reaches the same step and update counts as an uninterrupted
    run, and a comparable evaluation (not bit-identical: the lanes restart their episodes at
    the resume, see agents.train)."""
    cfg_path = _config(tmp_path, total=1600, checkpoint_freq=64)
    out = tmp_path / "killed"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, "-m", "agents.train", "--config", str(cfg_path),
                             "--seed", "5", "--out", str(out), "--no-progress"],
                            cwd=tmp_path, env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE)
    deadline = time.monotonic() + 300
    while not list((out / CHECKPOINTS).glob("ppo_*_steps.json")):
        assert proc.poll() is None, proc.stderr.read().decode()
        assert time.monotonic() < deadline, "no checkpoint within 300 s"
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL
    m = json.loads((out / "manifest.json").read_text())
    assert m["status"] == "running"
    assert run_train(_args("--resume", str(out), "--no-progress")) == 0
    m = json.loads((out / "manifest.json").read_text())
    assert m["status"] == "finished" and len(m["interruptions"]) == 1
    assert m["interruptions"][0]["at_timesteps"] < 1600
    pol = load_policy(out / "policy")
    act, _ = pol.predict(np.zeros((3, 14), np.float32))
    assert act.shape == (3, 12) and np.all(np.isfinite(act))

    ref = tmp_path / "uninterrupted"
    assert run_train(_args("--config", str(cfg_path), "--seed", "5", "--out", str(ref),
                           "--no-progress")) == 0
    r = json.loads((ref / "manifest.json").read_text())
    assert r["timesteps_done"] == m["timesteps_done"] == 1600
    assert r["n_updates"] == m["n_updates"]
    a, b = r["final_evaluation"]["policy_pct"], m["final_evaluation"]["policy_pct"]
    assert abs(a - b) < 10.0, (a, b)
