"""Fault injection: interrupted and killed leaderboard runs (the cache), a full disk, policies
that raise or return NaN mid-episode, untrusted model files, bad command-line numbers.

Training faults (SIGKILL during training, a corrupted checkpoint) are in test_faults_train.py.
"""

from __future__ import annotations

import errno
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from ieds_gym import _io
from ieds_gym.cli import main
from ieds_gym.evaluation.cache import ResultsCache, policy_fingerprint
from ieds_gym.evaluation.evaluator import PolicyError, PolicySpec, ZeroPolicy, evaluate_entry
from ieds_gym.evaluation.registry import user_policy
from ieds_gym.evaluation.report import run_leaderboard
from ieds_gym.evaluation.suite import NUISANCE, SuiteEntry
from ieds_gym.tasks.scenarios import condition1, operating_point

ROOT = Path(__file__).resolve().parents[1]
# short entries (the physics is tested elsewhere): 600 agent steps, metrics over 4 periods
TINY = SuiteEntry("condition1", condition1(), NUISANCE, episode_duration=0.06,
                  metric_start=0.0)
TINY_OP = SuiteEntry("op", operating_point(1500.0, 15.0), NUISANCE, episode_duration=0.06,
                     metric_start=0.0, group="heldout")
SEEDS = [3, 4]
#: agent step at which the faulty policies below fail
FAIL_AT = 400


class Feedback:
    """A stateless feedback policy: -g (i_meas - i_ref) on d and q."""

    interrupt = False  # class switch for the Ctrl-C test: not part of the policy's code

    def __init__(self, gain: float = 2.0):
        self.gain = gain

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        if Feedback.interrupt:
            raise KeyboardInterrupt
        obs = np.atleast_2d(observation)
        return np.clip(-self.gain * (obs[:, 0:2] - obs[:, 2:4]), -1, 1).astype(np.float32), state


class FailsMidEpisode(Feedback):
    """Raises (or returns NaN) at agent step FAIL_AT of each episode."""

    def __init__(self, nan: bool = False):
        super().__init__()
        self.nan = nan
        self.k = 0

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        self.k = 0 if episode_start is not None and np.all(episode_start) else self.k + 1
        a, state = super().predict(observation, state, episode_start, deterministic)
        if self.k == FAIL_AT:
            if self.nan:
                a[:] = np.nan
            else:
                raise ZeroDivisionError("division by zero in the user's controller")
        return a, state


def _policies(*extra):
    return [PolicySpec("none", ZeroPolicy, kind="reference"),
            PolicySpec("qpmr_ffhc", Feedback, kind="classical"),  # stands in as the reference
            *extra]


@pytest.fixture
def tiny_suite(monkeypatch):
    """The CLI's suite entries replaced by TINY (the commands themselves are unchanged)."""
    import ieds_gym.evaluation.suite as S

    monkeypatch.setattr(S, "get_entries", lambda names, quick=False: [TINY])


def cli_with_tiny_suite(argv: list[str]) -> int:
    """``ieds-gym ARGV`` with the suite replaced by TINY and TINY_OP (for subprocesses)."""
    import ieds_gym.evaluation.suite as S

    S.get_entries = lambda names, quick=False: [TINY, TINY_OP]
    return main(argv)


def _files(d: Path) -> dict[str, bytes]:
    return {p.relative_to(d).as_posix(): p.read_bytes() for p in sorted(d.rglob("*"))
            if p.is_file() and "cache" not in p.relative_to(d).parts}


# --------------------------------------------------------------------------- cache ---
def test_interrupted_run_resumes_from_the_cache_byte_identical(tmp_path, monkeypatch):
    """Ctrl-C in the 3rd of 4 cells; the re-run computes only the missing cells and writes
    the same bytes as an uninterrupted run without the cache."""
    import ieds_gym.evaluation.report as R

    pols, entries = _policies(), [TINY, TINY_OP]
    ref = run_leaderboard(pols, entries, SEEDS, tmp_path / "ref", progress=False)
    calls = []

    def compute(spec, entry, seeds, env_id, **kw):
        calls.append((spec.name, entry.name))
        Feedback.interrupt = len(calls) == 4  # qpmr_ffhc on op: Ctrl-C inside its predict
        return evaluate_entry(spec, entry, seeds, env_id, **kw)

    monkeypatch.setattr(R, "evaluate_entry", compute)
    monkeypatch.setattr(Feedback, "interrupt", False)
    with pytest.raises(KeyboardInterrupt):
        run_leaderboard(pols, entries, SEEDS, tmp_path / "out", progress=False,
                        cache=ResultsCache(tmp_path / "out" / "cache"))
    assert not (tmp_path / "out" / "leaderboard.json").exists()
    calls.clear()
    cache = ResultsCache(tmp_path / "out" / "cache")
    res = run_leaderboard(pols, entries, SEEDS, tmp_path / "out", progress=False, cache=cache)
    assert calls == [("qpmr_ffhc", "op")]  # the 3 finished cells were reused
    assert (cache.hits, cache.misses) == (6, 2)
    assert res["records"] == ref["records"]
    assert _files(tmp_path / "out") == _files(tmp_path / "ref")
    assert _io.verify_manifest(tmp_path / "out", exclude=["cache"]) == []


def test_cache_key_follows_policy_entry_and_seed(tmp_path):
    cache = ResultsCache(tmp_path)
    a = PolicySpec("weak", lambda: Feedback(0.5), kind="user")
    env = "ieds_gym/TorqueRipple-v1"
    k = cache.key(a, TINY, 3, env)
    assert k == ResultsCache(tmp_path).key(a, TINY, 3, env)  # stable, no object ids
    assert k != cache.key(a, TINY, 4, env)
    assert k != cache.key(a, TINY_OP, 3, env)
    assert k != cache.key(a, TINY, 3, "ieds_gym/BearingForce-v1")
    assert k != ResultsCache(tmp_path).key(PolicySpec("weak", Feedback, {"action_period": 2},
                                                      kind="user"), TINY, 3, env)
    # a model directory's content is part of the policy's hash
    d = tmp_path / "model"
    d.mkdir()
    (d / "policy.npz").write_bytes(b"1")
    m = PolicySpec("m", ZeroPolicy, source=str(d))
    before = policy_fingerprint(m)
    (d / "policy.npz").write_bytes(b"2")
    assert policy_fingerprint(m) != before
    assert "tests" in policy_fingerprint(a)["code"]  # the source of the factory's package


def test_cache_key_of_a_residual_agent_follows_its_base(tmp_path, monkeypatch):
    # a residual agent's actions depend on its base's code, which its own factory does not
    # hold: the spec names the base in `uses`, and the base's fingerprint joins the key
    from ieds_gym.evaluation import cache as C
    from ieds_gym.evaluation import registry

    shipped = {s.name: s for s in registry.policies()}["ppo_torque_ripple_generalist"]
    assert shipped.uses == ("speed_resonant",)
    fp = policy_fingerprint(shipped)
    assert "baselines" in fp["uses"]["speed_resonant"]["code"]
    env = "ieds_gym/TorqueRipple-v1"
    agent = PolicySpec("agent", lambda: Feedback(0.5), kind="agent", uses=("base",))
    bases = {"base": PolicySpec("base", lambda: Feedback(0.5), source="v1")}
    monkeypatch.setattr(C, "get_policy", lambda name: bases[name])
    k = ResultsCache(tmp_path).key(agent, TINY, 3, env)
    bases["base"] = PolicySpec("base", lambda: Feedback(0.5), source="v2")
    assert ResultsCache(tmp_path).key(agent, TINY, 3, env) != k


def test_corrupted_cache_file_is_recomputed(tmp_path):
    cache = ResultsCache(tmp_path)
    spec = PolicySpec("none", ZeroPolicy)
    rows = cache.rows(evaluate_entry, spec, TINY, [5], "ieds_gym/TorqueRipple-v1")
    (f,) = tmp_path.rglob("*.json")
    f.write_text(f.read_text()[:40])  # e.g. a disk error; atomic writes never leave this
    again = ResultsCache(tmp_path)
    assert again.rows(evaluate_entry, spec, TINY, [5], "ieds_gym/TorqueRipple-v1") == rows
    assert (again.hits, again.misses) == (0, 1)


def test_cli_no_cache_recomputes(tmp_path, tiny_suite):
    argv = ["evaluate", "--policy", "none", "--scenario", "condition1", "--seeds", "20000",
            "--no-references", "--out", str(tmp_path)]  # one cell: none alone
    assert main(argv) == 0
    first = (tmp_path / "evaluate_none_condition1.json").read_bytes()
    rows = list((tmp_path / "cache").rglob("*.json"))
    assert len(rows) == 1
    mtime = rows[0].stat().st_mtime_ns
    assert main(argv) == 0
    assert rows[0].stat().st_mtime_ns == mtime  # read, not rewritten
    assert (tmp_path / "evaluate_none_condition1.json").read_bytes() == first
    rows[0].write_text(rows[0].read_text().replace('"Te_pp": ', '"Te_pp": 1'))  # a poisoned row
    assert main(argv) == 0
    assert (tmp_path / "evaluate_none_condition1.json").read_bytes() != first  # it was used
    assert main([*argv, "--no-cache"]) == 0
    assert (tmp_path / "evaluate_none_condition1.json").read_bytes() == first
    assert _io.verify_manifest(tmp_path, exclude=["cache"]) == []


# ----------------------------------------------------------------------- full disk ---
def test_full_disk_keeps_previous_outputs_and_the_rerun_uses_the_cache(tmp_path, monkeypatch):
    out = tmp_path / "out"
    run_leaderboard(_policies(), [TINY], SEEDS, out, progress=False,
                    cache=ResultsCache(out / "cache"))
    before = _files(out)
    seeds = [3, 4, 5]  # a new run into the same directory; the disk fills up at the .md

    real = _io._open_for_write

    def failing(path):
        if "leaderboard.md" in path.name:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))
        return real(path)

    monkeypatch.setattr(_io, "_open_for_write", failing)
    cache = ResultsCache(out / "cache")
    with pytest.raises(OSError, match="No space left on device"):
        run_leaderboard(_policies(), [TINY], seeds, out, progress=False, cache=cache)
    assert (cache.hits, cache.misses) == (4, 2)  # only seed 5 was new
    now = _files(out)
    assert now["leaderboard.md"] == before["leaderboard.md"]  # the old file, whole
    assert json.loads(now["leaderboard.json"])["meta"]["seeds"] == seeds  # written before
    assert not [p for p in out.iterdir() if ".tmp" in p.name]
    monkeypatch.setattr(_io, "_open_for_write", real)  # space freed
    cache = ResultsCache(out / "cache")
    run_leaderboard(_policies(), [TINY], seeds, out, progress=False, cache=cache)
    assert cache.misses == 0
    assert _io.verify_manifest(out, exclude=["cache"]) == []


def test_cli_reports_a_full_disk_without_traceback(tmp_path, monkeypatch, capsys, tiny_suite):
    def failing(path):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))

    monkeypatch.setattr(_io, "_open_for_write", failing)
    rc = main(["evaluate", "--policy", "none", "--seeds", "20000", "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert rc == 1
    assert "No space left on device" in err and "run the same command again" in err
    assert "Traceback" not in err


# ----------------------------------------------------------------- failing policies ---
@pytest.mark.parametrize("nan", [False, True], ids=["raises", "nan"])
def test_policy_failing_mid_episode_marks_its_cell_failed(tmp_path, nan):
    bad = PolicySpec("flaky", lambda: FailsMidEpisode(nan=nan), kind="user")
    with pytest.raises(PolicyError, match=f"at agent step {FAIL_AT} of 600"):
        evaluate_entry(bad, TINY, SEEDS)
    cache = ResultsCache(tmp_path / "cache")
    res = run_leaderboard(_policies(bad), [TINY], SEEDS, tmp_path, progress=False,
                          cache=cache)
    why = "returned non-finite actions" if nan else \
        "raised ZeroDivisionError: division by zero in the user's controller"
    (failed,) = res["failed"]
    assert failed["policy"] == "flaky" and failed["scenario"] == "condition1"
    assert why in failed["reason"] and f"agent step {FAIL_AT}" in failed["reason"]
    per_seed = json.loads((tmp_path / "per_seed.json").read_text())["condition1"]
    assert all(r["failed"] and why in r["reason"] for r in per_seed["flaky"])
    assert all(r["score"] == 1.0 for r in per_seed["qpmr_ffhc"])  # the others complete
    assert {r["policy"] for r in res["records"]} == {"none", "qpmr_ffhc"}
    md = (tmp_path / "leaderboard.md").read_text()
    assert "## Failed cells" in md and why in md
    assert not list((tmp_path / "cache").glob("flaky/**/*.json"))  # failures are not cached


# ------------------------------------------------------------------------ untrusted ---
@pytest.fixture(scope="module")
def sb3_run(tmp_path_factory):
    """A tiny trained PPO saved as ``ieds-gym train`` saves it: a run directory with
    final_model.zip, vecnormalize.pkl and manifest.json."""
    from tests.test_agents_policy import HARMONIC, IDS, _trained

    model, vn = _trained()
    run = tmp_path_factory.mktemp("run")
    model.save(run / "final_model.zip")
    vn.save(str(run / "vecnormalize.pkl"))
    cfg = {"env_id": IDS[0], "env": HARMONIC, "vec_normalize": {"enabled": True},
           "residual": {"enabled": False}}
    (run / "manifest.json").write_text(json.dumps({"config": cfg, "seed": 0}))
    return model, vn, run


def test_zip_and_pickle_models_are_refused_by_default(sb3_run, capsys):
    from agents.policy_io import UntrustedFileError, load_policy

    run = sb3_run[2]
    safe_route = r"refused by default. Safe route: .*'ieds-gym export"
    for f in ("final_model.zip", "vecnormalize.pkl"):
        with pytest.raises(PolicyError, match=safe_route):  # before any loader runs
            user_policy(str(run / f))
        with pytest.raises(UntrustedFileError, match=safe_route):  # the library refuses too
            load_policy(run / f)
    for cmd in (["evaluate", "--policy", str(run / "final_model.zip")],
                ["leaderboard", "--quick", "--user-policy", str(run / "final_model.zip")]):
        assert main(cmd) == 2
        err = capsys.readouterr().err
        assert "can run arbitrary code" in err and "ieds-gym export" in err
        assert "--trust-pickle" in err and "Traceback" not in err
    spec = user_policy(str(run / "final_model.zip"), trust_pickle=True)
    assert spec.make().n_act == 12


def test_export_converts_an_sb3_run_into_the_safe_format(sb3_run, tmp_path, capsys):
    from agents.policy_io import load_policy
    from tests.test_agents_policy import _observations

    model, vn, run = sb3_run
    assert main(["export", str(run / "final_model.zip"), "--out", str(tmp_path / "p")]) == 0
    assert "max |action - SB3 action| =" in capsys.readouterr().out
    pol = load_policy(tmp_path / "p")  # no pickle
    obs = _observations()
    np.testing.assert_allclose(pol.predict(obs)[0],
                               model.predict(vn.normalize_obs(obs), deterministic=True)[0],
                               atol=1e-5)
    assert pol.config["training"]["vecnormalize"] == "vecnormalize.pkl"
    assert _io.verify_manifest(tmp_path / "p") == []
    spec = user_policy(str(tmp_path / "p"))  # the safe route needs no --trust-pickle
    assert spec.kind == "user"
    # without a manifest the env must be named
    lone = tmp_path / "lone"
    lone.mkdir()
    (lone / "m.zip").write_bytes((run / "final_model.zip").read_bytes())
    with pytest.raises(SystemExit) as e:
        main(["export", str(lone / "m.zip"), "--out", str(tmp_path / "q")])
    assert e.value.code == 2
    assert "--env ID and --env-kwargs JSON" in capsys.readouterr().err


# --------------------------------------------------------------- command-line numbers ---
@pytest.mark.parametrize("argv, message", [
    (["leaderboard", "--seeds", "-5"], "argument --seeds: invalid seed value: '-5'"),
    (["leaderboard", "--seeds", "1.5"], "argument --seeds: invalid seed value: '1.5'"),
    (["evaluate", "--policy", "none", "--seeds", "x"], "argument --seeds: invalid seed"),
    (["simulate", "--duration", "-1"], "argument --duration: invalid positive number"),
    (["simulate", "--duration", "inf"], "argument --duration: invalid positive number"),
    (["simulate", "--dt", "0"], "argument --dt: invalid positive number value: '0'"),
    (["simulate", "--seed", "-1"], "argument --seed: invalid seed value: '-1'"),
    (["simulate", "--speed-rpm", "nan"], "argument --speed-rpm: invalid number value: 'nan'"),
    (["simulate", "--torque-nm", "ten"], "argument --torque-nm: invalid number value"),
    (["train", "--seed", "-3"], "argument --seed: invalid seed value: '-3'"),
    (["train", "--timesteps", "0"], "argument --timesteps: invalid count value: '0'"),
    (["train", "--n-envs", "2.5"], "argument --n-envs: invalid count value: '2.5'"),
])
def test_bad_numbers_are_argparse_errors_before_any_work(argv, message, capsys, tmp_path):
    with pytest.raises(SystemExit) as e:
        main([*argv, "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert e.value.code == 2
    assert err.startswith("usage: ieds-gym ") and f"error: {message}" in err
    assert "Traceback" not in err
    assert not (tmp_path / "out").exists()  # nothing ran


def test_bad_seed_through_the_installed_command_has_no_traceback():
    r = subprocess.run([sys.executable, "-m", "ieds_gym.cli", "leaderboard", "--seeds", "-5"],
                       cwd=ROOT, capture_output=True, text=True, check=False)
    assert r.returncode == 2
    assert "error: argument --seeds: invalid seed value: '-5'" in r.stderr
    assert "Traceback" not in r.stderr


# --------------------------------------------------------------------------- SIGKILL ---
LB = ["leaderboard", "--policies", "qpmr", "--seeds", "20000", "20001", "--quiet"]


def _cli(*args: str) -> list[str]:
    code = ("import sys; from tests.test_faults import cli_with_tiny_suite; "
            "sys.exit(cli_with_tiny_suite(sys.argv[1:]))")
    return [sys.executable, "-c", code, *args]


@pytest.mark.slow
def test_sigkill_during_a_leaderboard_run_then_the_rerun_completes_byte_identical(tmp_path):
    """The real ``ieds-gym leaderboard`` (none, qpmr_ffhc, qpmr; 2 entries, 2 seeds: 6 cells)
    killed with SIGKILL once 3 seed results are cached (a cell may be half-stored); the same
    command again reuses them, computes the rest and writes the same bytes as a run without
    the cache."""
    out = tmp_path / "killed"
    p = subprocess.Popen(_cli(*LB, "--out", str(out)), cwd=ROOT, stdout=subprocess.DEVNULL,
                         stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 900
    def cached() -> int:  # finished rows (a SIGKILL may leave a hidden temporary file)
        return len(list((out / "cache").rglob("seed*.json")))

    while cached() < 3 and p.poll() is None:
        assert time.monotonic() < deadline
        time.sleep(0.02)
    p.send_signal(signal.SIGKILL)
    p.wait()
    assert p.returncode == -signal.SIGKILL, "the run finished before it could be killed"
    n_cached = cached()
    assert 3 <= n_cached < 12 and not (out / "leaderboard.json").exists()
    r = subprocess.run(_cli(*LB, "--out", str(out)), cwd=ROOT, capture_output=True, text=True,
                       check=True)
    assert f"cache {out / 'cache'}/: {n_cached} seed results reused, {12 - n_cached} computed" \
        in r.stdout
    subprocess.run(_cli(*LB, "--out", str(tmp_path / "fresh"), "--no-cache"), cwd=ROOT,
                   check=True, capture_output=True)
    assert _files(out) == _files(tmp_path / "fresh")
    assert _io.verify_manifest(out, exclude=["cache"]) == []
