"""The submitter's path, as a user walks it: commands typed in a shell, from a folder of their own.

Every command runs in a subprocess through the installed ``ieds-gym`` script (or ``python``),
with the working directory a temporary folder that holds the user's module, exactly as the
README's "Submitting a policy" section tells a user to do.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shlex
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

import ieds_gym
from ieds_gym import tasks as T
from ieds_gym.evaluation import catalog

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent


def sh(cmd: str, cwd: Path, env: dict[str, str] | None = None,
       timeout: float = 1800) -> subprocess.CompletedProcess[str]:
    """Run ``cmd`` as typed (``ieds-gym`` and ``python`` from this interpreter's venv)."""
    argv = shlex.split(cmd)
    if argv[0] in ("ieds-gym", "python"):
        argv[0] = str(BIN / argv[0]) if argv[0] == "ieds-gym" else sys.executable
    full_env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}  # as a user has it
    full_env.update(env or {})
    return subprocess.run(argv, cwd=cwd, capture_output=True, text=True, env=full_env,
                          timeout=timeout, check=False)


# --------------------------------------------------------------- licence and citation ---
def test_license_is_mit_as_pyproject_says():
    meta = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert meta["license"]["text"] == "MIT"
    text = (ROOT / "LICENSE").read_text()
    assert text.startswith("MIT License\n")
    assert "Permission is hereby granted, free of charge" in text


def test_citation_names_the_project_and_the_paper():
    cff = (ROOT / "CITATION.cff").read_text()
    top = {m.group(1): m.group(2).strip().strip('"') for m in
           re.finditer(r"^([a-z-]+):[ ]*(.*)$", cff, flags=re.M)}
    assert top["cff-version"] == "1.2.0" and top["type"] == "software"
    assert top["version"] == ieds_gym.__version__
    assert top["license"] == "MIT" and top["title"].startswith("ieds-gym")
    ref = cff[cff.index("references:"):]
    assert "type: article" in ref and "doi: 10.3390/act14080386" in ref
    assert "journal: Actuators" in ref and "year: 2025" in ref and "start: 386" in ref
    families = re.findall(r"family-names: (\w+)", ref)
    assert families == ["Cui", "Lu", "Xu", "Zhang", "Zou"]
    assert "\t" not in cff  # YAML forbids tabs in indentation


# -------------------------------------------------------------------- ieds-gym list -----
def test_list_shows_what_exists(tmp_path):
    r = sh("ieds-gym list", tmp_path)
    assert r.returncode == 0, r.stderr
    for section in catalog.SECTIONS:
        assert f"{section}:" in r.stdout
    for env_id in ieds_gym.ENV_IDS:
        assert env_id in r.stdout
    for name in ("none", "qpmr_ffhc", "speed_resonant", "ppo_torque_ripple"):
        assert re.search(rf"^{name}\s", r.stdout, flags=re.M), name
    from ieds_gym.evaluation.suite import default_suite

    for e in default_suite():
        assert re.search(rf"^{e.name}\s", r.stdout, flags=re.M), e.name
    for sc in ("condition1", "condition2", "sensor_offset", "random", "op"):
        assert re.search(rf"^{sc}\s", r.stdout, flags=re.M), sc

    r = sh("ieds-gym list entries", tmp_path)
    assert r.returncode == 0 and "perturbed" in r.stdout and "envs:" not in r.stdout
    r = sh("ieds-gym list bogus", tmp_path)
    assert r.returncode == 2
    assert "invalid choice: 'bogus'" in r.stderr and "'policies'" in r.stderr


# ---------------------------------------------------------- the README observation table -
def _readme_block(marker: str) -> str:
    text = (ROOT / "README.md").read_text()
    start = text.index(f"<!-- {marker} -->")
    end = text.index(f"<!-- /{marker} -->")
    return text[start:end].split("-->", 1)[1].strip()


def test_readme_observation_table_is_generated_from_tasks(tmp_path):
    block = _readme_block("observation table: ieds-gym list observation")
    assert block == catalog.observation_table()
    rows = [[c.strip() for c in ln.strip("|").split("|")] for ln in block.splitlines()[2:]]
    assert [int(r[0]) for r in rows] == list(range(T.N_OBS))
    assert tuple(r[1].strip("`") for r in rows) == T.OBS_NAMES
    assert tuple(r[2] for r in rows) == T.OBS_UNITS
    assert [float(r[3]) for r in rows] == T.OBS_SCALES.tolist()
    assert [float(r[4]) for r in rows] == T.OBS_LOW.tolist()
    assert [float(r[5]) for r in rows] == T.OBS_HIGH.tolist()
    assert all(r[6] for r in rows)  # every element explained
    r = sh("ieds-gym list observation", tmp_path)
    assert r.returncode == 0 and r.stdout.strip() == block


# ------------------------------------------------------------- compile-on-first-use notice -
KERNEL = """
from numba import njit

@njit(cache=True)
def twice(x):
    return 2.0 * x
"""


def test_compile_notice_once_with_its_time_and_silent_from_cache(tmp_path):
    (tmp_path / "userkernel.py").write_text(KERNEL)
    code = ("from ieds_gym._compile_notice import install; install(); "
            "import userkernel; print(userkernel.twice(2.0))")
    env = {"NUMBA_CACHE_DIR": str(tmp_path / "cache"), "PYTHONPATH": str(tmp_path)}
    first = sh(f"python -c {shlex.quote(code)}", tmp_path, env)
    assert first.returncode == 0, first.stderr
    assert first.stdout.strip() == "4.0"
    lines = [ln for ln in first.stderr.splitlines() if ln.startswith("ieds-gym:")]
    assert lines[0].startswith("ieds-gym: compiling numba kernels on first use")
    m = re.fullmatch(r"ieds-gym: compiled 1 numba kernel\(s\) in (\d+\.\d) s \(first use.*",
                     lines[1])
    assert m and 0.0 <= float(m.group(1)) < 120  # a tiny kernel can round to 0.0 s
    second = sh(f"python -c {shlex.quote(code)}", tmp_path, env)
    assert second.returncode == 0 and second.stdout.strip() == "4.0"
    assert "ieds-gym:" not in second.stderr  # loaded from the cache: nothing to say


@pytest.mark.slow
def test_first_simulate_says_it_compiles(tmp_path):
    r = sh("ieds-gym simulate --duration 0.3 --no-figures --quiet --out sim", tmp_path,
           {"NUMBA_CACHE_DIR": str(tmp_path / "fresh-cache")})
    assert r.returncode == 0, r.stderr
    assert r.stderr.splitlines()[0].startswith("ieds-gym: compiling numba kernels on first use")
    assert re.search(r"ieds-gym: compiled \d+ numba kernel\(s\) in \d+\.\d s", r.stderr)


# ------------------------------------------------------------------ policy specs -------
def _readme_section() -> str:
    text = (ROOT / "README.md").read_text()
    start = text.index("### Submitting a policy")
    return text[start:text.index("\n## ", start)]


def readme_module() -> str:
    """The user module of the README's "Submitting a policy" section, as written there."""
    block = re.search(r"```python\n# mypkg/pctrl.py\n(.*?)```", _readme_section(), re.S)
    assert block, "the README's section shows mypkg/pctrl.py"
    return block.group(1)


def readme_commands() -> list[str]:
    """Every command of the section's bash blocks, in order."""
    blocks = re.findall(r"```bash\n(.*?)```", _readme_section(), re.S)
    return [ln.strip() for b in blocks for ln in b.splitlines() if ln.strip()]


#: The README's commands, each run as written by a test below (asserted equal to the README).
LIST_ALL = "ieds-gym list"
EVALUATE_MINE = ("ieds-gym evaluate --policy mine=mypkg.pctrl:PRipple --seeds 20000 20001 20002 "
                 "20003 20004")
AGAINST_PUBLISHED = ("ieds-gym leaderboard --user-policy mine=mypkg.pctrl:PRipple "
                     "--against-published --out out/mine")

EXTRA_MODULE = '''
import numpy as np


class NoKeywords:
    def predict(self, obs):
        return np.zeros((len(obs), 2), np.float32)


class TenVolts:
    """Written for the 10 V default; declares a 2 V env to show the refusal."""

    env_kwargs = {"max_voltage": 2.0}

    def set_env_config(self, config):
        if config.max_voltage != 10.0:
            raise ValueError(f"tuned for max_voltage 10 V, got {config.max_voltage} V")

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        return np.zeros((len(observation), 2), np.float32), state
'''


def _make_user_folder(root: Path) -> Path:
    (root / "mypkg").mkdir()
    (root / "mypkg" / "__init__.py").write_text("")
    (root / "mypkg" / "pctrl.py").write_text(readme_module())
    (root / "extra.py").write_text(EXTRA_MODULE)
    return root


@pytest.fixture(scope="module")
def user_folder(tmp_path_factory) -> Path:
    """A user's folder holding the README's ``mypkg/pctrl.py`` and ``extra.py``."""
    return _make_user_folder(tmp_path_factory.mktemp("user"))


@pytest.fixture()
def user_dir(tmp_path, monkeypatch):
    """The same, as the current directory of this process (for in-process checks)."""
    _make_user_folder(tmp_path)
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "path", [p for p in sys.path if p not in ("", str(tmp_path))])
    for m in [m for m in sys.modules if m == "mypkg" or m.startswith("mypkg.")]:
        monkeypatch.delitem(sys.modules, m)
    return tmp_path


def test_readme_commands_are_the_tested_ones():
    assert readme_commands() == [LIST_ALL, EVALUATE_MINE, AGAINST_PUBLISHED]


def test_spec_forms_and_their_errors(user_dir):
    from ieds_gym.evaluation import specs as S
    from ieds_gym.evaluation.evaluator import PolicyError, check_predict

    assert S.split_name("mine=mypkg.pctrl:PRipple") == ("mine", "mypkg.pctrl:PRipple")
    assert S.split_name("mypkg.pctrl:PRipple") == (None, "mypkg.pctrl:PRipple")
    assert S.split_name("./a=b/ctrl.py:PRipple") == (None, "./a=b/ctrl.py:PRipple")
    with pytest.raises(PolicyError, match="allowed characters"):
        S.split_name("my ctrl=extra.py:TenVolts")
    obj, origin = S.import_object("mypkg.pctrl:PRipple")  # cwd on the path, no PYTHONPATH
    assert obj.__name__ == "PRipple" and origin == user_dir / "mypkg" / "pctrl.py"
    obj, origin = S.import_object("mypkg/pctrl.py:PRipple")
    assert obj.__name__ == "PRipple" and origin == user_dir / "mypkg" / "pctrl.py"
    assert S.sha256_path(origin) == hashlib.sha256(readme_module().encode()).hexdigest()
    with pytest.raises(PolicyError, match=r"no module named 'nopkg' in the current directory"):
        S.import_object("nopkg.ctrl:X")
    with pytest.raises(PolicyError, match=r"has no 'Nope'; candidates .*\['NoKeywords', "
                                          r"'TenVolts'\]"):
        S.import_object("extra.py:Nope")
    with pytest.raises(PolicyError, match="name the object, extra.py:OBJECT"):
        S.import_object("extra.py")
    pol = S.instantiate(S.import_object("extra.py:NoKeywords")[0], "nk")
    with pytest.raises(PolicyError, match=r"NoKeywords.predict\(obs\) cannot take .*expected "
                                          r"predict\(self, observation, state=None"):
        check_predict(pol, "nk")


def test_registry_spec_records_name_spec_hash_kind(user_dir):
    from ieds_gym.evaluation import registry

    spec = registry.user_policy("mine=mypkg/pctrl.py:PRipple")
    assert (spec.name, spec.spec, spec.kind) == ("mine", "mypkg/pctrl.py:PRipple", "user")
    assert spec.hash == hashlib.sha256(readme_module().encode()).hexdigest()
    assert registry.user_policy("mypkg.pctrl:PRipple").name == "PRipple"
    shipped = {s.name: s for s in registry.policies()}
    assert all(len(s.hash) == 64 for n, s in shipped.items() if n != "none")
    assert "ieds_gym/TorqueRipple-v1" in shipped["ppo_torque_ripple"].trained_on


def test_a_residual_export_given_as_a_path_runs_with_its_base_as_the_shipped_one(tmp_path):
    """``--user-policy DIR`` of a residual agent's export: wrapped with the base its
    policy.json names, the base in ``uses`` (cache key), the same actions as the registry's."""
    import numpy as np

    from agents.wrappers import ResidualPolicy
    from ieds_gym.envs.rollout import rollout
    from ieds_gym.evaluation import registry

    d = ROOT / "agents" / "models" / "ppo_torque_ripple_generalist"
    spec = registry.user_policy(f"mine={d}")
    shipped = registry.get_policy("ppo_torque_ripple_generalist")
    assert (spec.name, spec.kind, spec.spec) == ("mine", "user", str(d))
    assert spec.uses == shipped.uses == ("speed_resonant",)
    assert spec.env_kwargs == shipped.env_kwargs and spec.hash == shipped.hash
    assert spec.trained_on == shipped.trained_on and "random" in spec.trained_on
    mine, ref = spec.make(), shipped.make()
    assert isinstance(mine, ResidualPolicy) and mine.base.config == ref.base.config
    assert mine.residual_gain == ref.residual_gain
    kw = {"scenario": "sensor_offset", "episode_duration": 0.05, **spec.env_kwargs}
    a, b = rollout(mine, kw, [10_000]), rollout(ref, kw, [10_000])
    np.testing.assert_array_equal(a.records[0], b.records[0])
    assert not np.array_equal(a.records[0], rollout(ref.base, kw, [10_000]).records[0])
    # a base that is not a registered classical policy is refused when the spec is read
    import shutil

    from ieds_gym.evaluation.evaluator import PolicyError

    for base in ("nope", "ppo_torque_ripple"):
        bad = tmp_path / base
        shutil.copytree(d, bad)
        cfg = json.loads((bad / "policy.json").read_text())
        cfg["residual"]["base"] = base
        (bad / "policy.json").write_text(json.dumps(cfg))
        with pytest.raises(PolicyError, match=rf"{bad}: a residual agent on base '{base}' "
                                              r"\(policy.json 'residual.base'\), not a "
                                              r"registered classical policy"):
            registry.user_policy(str(bad))


# ------------------------------------------------------- evaluate, as the README types it --
def test_evaluate_a_user_module_beside_the_references(user_folder):
    r = sh(EVALUATE_MINE, user_folder)
    assert r.returncode == 0, r.stderr
    out = r.stdout
    assert "mine on condition1, seeds [20000, 20001, 20002, 20003, 20004]" in out
    table = out[out.index("beside the references"):]
    for name in ("mine ", "none ", "qpmr_ffhc ", "(best classical)"):
        assert name in table, name
    assert "warning" not in out  # 5 seeds
    js = json.loads((user_folder / "out/evaluate/evaluate_mine_condition1.json").read_text())
    assert js["spec"] == "mypkg.pctrl:PRipple" and js["kind"] == "user"
    assert js["hash"] == hashlib.sha256(readme_module().encode()).hexdigest()
    assert {"none", "qpmr_ffhc"} <= set(js["references"]) and len(js["references"]) == 3
    # the reduction is paired against the no-compensation run of the same seeds
    none_pp = js["references"]["none"]["Te_pp"]["mean"]
    mine_pp = js["summary"]["Te_pp"]["mean"]
    red = js["summary"]["Te_pp_reduction_pct"]["mean"]
    assert red == pytest.approx(100 * (1 - mine_pp / none_pp), abs=0.5)
    assert 20 < red < 80  # a proportional loop on the current error helps, within reason

    r = sh("ieds-gym evaluate --policy mine=mypkg.pctrl:PRipple --seeds 20000 --no-references",
           user_folder)
    assert r.returncode == 0, r.stderr
    assert ("warning: 1 seed(s) give wide intervals" in r.stdout
            and "ieds-gym leaderboard --user-policy mine=mypkg.pctrl:PRipple "
                "--against-published" in r.stdout)


def test_errors_name_what_is_allowed(user_folder):
    cases = {
        "ieds-gym evaluate --policy bogus": r"unknown policy 'bogus': not a registered policy "
                                            r"\(\['none', 'qpmr'",
        "ieds-gym evaluate --policy extra.py:NoKeywords --seeds 20000":
            r"NoKeywords.predict\(obs\) cannot take the evaluator's call .*expected "
            r"predict\(self, observation, state=None, episode_start=None",
        "ieds-gym evaluate --policy extra.py:TenVolts --seeds 20000":
            r"policy 'TenVolts' refuses this env configuration \(max_voltage = 2.0 V.*tuned for "
            r"max_voltage 10 V",
        "ieds-gym evaluate --policy nopkg.ctrl:X": r"no module named 'nopkg' in the current "
                                                   r"directory",
        "ieds-gym evaluate --policy condition1 --scenario nope":
            r"argument --scenario: invalid choice: 'nope' \(choose from '?condition1'?, "
            r"'?condition2",
        "ieds-gym leaderboard --policies bogus --quick": r"unknown policies \['bogus'\]; "
                                                        r"registered: \[",
    }
    for cmd, pattern in cases.items():
        r = sh(cmd, user_folder)
        assert r.returncode == 2, (cmd, r.stdout, r.stderr)
        assert re.search(pattern, r.stderr), (cmd, r.stderr)
        assert "Traceback" not in r.stderr, cmd


def test_help_is_for_users_with_choices_and_defaults(tmp_path):
    top = sh("ieds-gym --help", tmp_path)
    assert top.returncode == 0
    assert "Thin" not in top.stdout and "delegates" not in top.stdout
    assert "torque ripple" in top.stdout and "typical use:" in top.stdout
    for cmd in ("simulate", "leaderboard", "evaluate", "train", "list"):
        assert re.search(rf"^\s+{cmd}\s", top.stdout, flags=re.M), cmd
    ev = sh("ieds-gym evaluate --help", tmp_path).stdout
    assert "(default: condition1)" in ev and "(default: out/evaluate)" in ev
    assert "perturbed" in ev and "qpmr_ffhc_tuned" in ev and "NAME=" in ev
    lb = sh("ieds-gym leaderboard --help", tmp_path).stdout
    assert "(default: out/leaderboard)" in lb and "20000-20009" in lb
    assert "ppo_torque_ripple_residual" in lb and "--against-published" in lb


# ------------------------------------------------------------ the published table -------
def test_published_table_is_the_current_suite_and_physics():
    from ieds_gym.evaluation import published as P
    from ieds_gym.evaluation import registry
    from ieds_gym.evaluation.report import ENV_ID
    from ieds_gym.evaluation.suite import EVAL_SEEDS, SUITE_VERSION, default_suite, get_entries

    pub = P.load_published()
    meta = pub["meta"]
    assert meta["env_id"] == ENV_ID and meta["suite_version"] == SUITE_VERSION
    assert meta["package_version"] == ieds_gym.__version__
    assert meta["seeds"] == list(EVAL_SEEDS)
    assert meta["entries"] == [e.name for e in default_suite()]
    assert [o["policy"] for o in pub["overall"]] == registry.names()
    for e in meta["entries"]:
        assert set(pub["per_seed"][e]) == set(registry.names())
    kinds = {o["kind"] for o in pub["overall"]}
    assert {"reference", "classical", "agent"} <= kinds and "user" not in kinds
    for r in pub["records"][:50]:
        assert {"spec", "hash", "kind", "seeds", "env_id", "package_version"} <= set(r)
    assert P.check_meta(pub, ENV_ID) == []
    # the physics that made it are today's (else: regenerate, P.REGENERATE says how)
    P.check_physics(pub, get_entries(["condition1"]), ENV_ID)


def _small_published(folder: Path) -> Path:
    """A published table of none and QPMR+FFHC on Condition 1, two seeds (a stand-in for the
    package's, which takes minutes to rank against)."""
    from ieds_gym.evaluation import published as P
    from ieds_gym.evaluation import registry
    from ieds_gym.evaluation.report import run_leaderboard
    from ieds_gym.evaluation.suite import get_entries

    specs = registry.select(["qpmr_ffhc"])
    run_leaderboard(specs, get_entries(["condition1"]), [20000, 20001], folder / "small",
                    progress=False)
    return P.publish(folder / "small", folder / "small.json", require_full=False)


def test_against_published_runs_only_the_new_policy_and_ranks_it(user_folder):
    small = _small_published(user_folder)
    pub = json.loads(small.read_text())
    cmd = ("ieds-gym leaderboard --user-policy mine=mypkg.pctrl:PRipple --against-published "
           f"--published {small} --out lb --quiet")
    r = sh(cmd, user_folder)
    assert r.returncode == 0, r.stderr
    assert "1 policies run x 1 entries x 2 seeds" in r.stdout
    assert re.search(r"^\| \d \| mine \(new\) \| user \|", r.stdout, flags=re.M)
    res = json.loads((user_folder / "lb" / "leaderboard.json").read_text())
    rows = {o["policy"]: o for o in res["overall"]}
    assert set(rows) == {"none", "qpmr_ffhc", "mine"}
    assert rows["mine"]["added"] is True and not rows["qpmr_ffhc"]["added"]
    for o in pub["overall"]:  # the published rows, as published
        assert {k: v for k, v in rows[o["policy"]].items() if k != "added"} == o
    mine = [x for x in res["records"] if x["policy"] == "mine"]
    assert mine and all(x["spec"] == "mypkg.pctrl:PRipple" and x["kind"] == "user"
                        and len(x["hash"]) == 64 for x in mine)
    page = (user_folder / "lb" / "index.html").read_text()
    assert 'class="card added" id="card-mine"' in page

    # a table of another env, or of other physics, is refused
    for what, edit, pattern in (
            ("env", lambda d: d["meta"].update(env_id="ieds_gym/TorqueRipple-v9"),
             r"the published table is for env_id 'ieds_gym/TorqueRipple-v9'"),
            ("physics", lambda d: d["per_seed"]["condition1"]["none"][0].update(Te_pp=2.0),
             r"physics differ from the published table's: no compensation on condition1, "
             r"seed 20000, gives Te p-p = 2\.3\d+ N·m, the table 2 N·m")):
        bad = json.loads(small.read_text())
        edit(bad)
        (user_folder / f"bad_{what}.json").write_text(json.dumps(bad))
        r = sh(cmd.replace(str(small), f"bad_{what}.json"), user_folder)
        assert r.returncode == 2 and re.search(pattern, r.stderr), r.stderr


@pytest.mark.slow
def test_readme_against_published_with_the_package_table(user_folder):
    r = sh(AGAINST_PUBLISHED, user_folder, timeout=1800)
    assert r.returncode == 0, r.stderr
    res = json.loads((user_folder / "out/mine/leaderboard.json").read_text())
    from ieds_gym.evaluation import published as P

    assert len(res["overall"]) == len(P.load_published()["overall"]) + 1
    assert [o["policy"] for o in res["overall"] if o["added"]] == ["mine"]


# --------------------------------------------------------- figures and summary.json -----
def test_figures_have_legends_and_the_overview_zooms_on_periods(tmp_path, monkeypatch):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ieds_gym.analysis import plots
    from ieds_gym.analysis.simulate import run_scenario
    from ieds_gym.tasks.scenarios import condition1

    res = run_scenario(condition1(duration=0.5), progress=False)
    figs = []
    monkeypatch.setattr(plt, "close", lambda fig=None: figs.append(fig))
    plots.plot_run(res, tmp_path, before=res)
    assert len(figs) == 6 and (tmp_path / "overview.png").stat().st_size > 20_000
    f_e = 4 * 1000 / 60
    for fig in figs:
        for ax in fig.axes:
            if not ax.lines:
                continue
            leg = ax.get_legend()
            assert leg is not None, ax.get_title()
            labels = [t.get_text() for t in leg.get_texts()]
            assert {"without HCC", "with HCC"} <= set(labels), (ax.get_title(), labels)
            styles = {ln.get_label(): (ln.get_color(), ln.get_linewidth()) for ln in ax.lines}
            assert styles["without HCC"] != styles["with HCC"]  # distinguishable
    overview = figs[-1]
    zoom = overview.axes[1]
    x = zoom.lines[0].get_xdata()
    assert x[-1] - x[0] == pytest.approx(plots.OVERVIEW_PERIODS / f_e, abs=2e-4)
    assert overview.axes[0].lines[0].get_xdata()[-1] > 0.45  # the whole run above


def test_simulate_with_a_controller_keeps_both_runs_in_summary(tmp_path):
    r = sh("ieds-gym simulate --controller qpmr_ffhc --duration 0.6 --quiet --out sim",
           tmp_path)
    assert r.returncode == 0, r.stderr
    s = json.loads((tmp_path / "sim" / "summary.json").read_text())
    before = s["uncompensated"]
    assert before["Te_pp"] > s["Te_pp"] > 0
    assert s["Te_pp_reduction_pct"] == pytest.approx(100 * (1 - s["Te_pp"] / before["Te_pp"]))
    assert before["window_s"] == s["window_s"]  # measured over the same window
    assert f"{before['Te_pp']:.3f} -> {s['Te_pp']:.3f}" in r.stdout
    assert (tmp_path / "sim" / "before_after" / "overview.png").is_file()
