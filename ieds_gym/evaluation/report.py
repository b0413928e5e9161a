"""Run the leaderboard and write ``leaderboard.json``, ``leaderboard.md`` and figures."""

from __future__ import annotations

import copy
import math
import platform
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .. import __version__
from .._io import save_figure, write_json, write_manifest, write_text
from .cache import ResultsCache, run_cell
from .evaluator import METRICS, PolicySpec, add_paired_metrics, evaluate_entry, finite
from .html import write_page
from .stats import iqm_ci, mean_ci, probability_of_improvement
from .suite import EVAL_SEEDS, SUITE_VERSION, SuiteEntry

ENV_ID = "ieds_gym/TorqueRipple-v1"
#: The suite's groups, in the order of the bearing-force table.
GROUPS = ("paper", "heldout", "perturbed")


#: What one (policy, entry) cell returns: per-seed metric rows and the first lane's
#: ``{policy name: (t, Te)}`` trace over the metric window.
CellResult = tuple[list[dict[str, Any]], dict[str, tuple[np.ndarray, np.ndarray]]]
#: Runs the cells ``[(policy, entry), ...]`` and returns their results in the same order,
#: calling ``done(i)`` as cell ``i`` finishes: :func:`serial_cells`, or the Ray runner of
#: :mod:`ieds_gym.evaluation.distributed`.
CellRunner = Callable[[Sequence[tuple[PolicySpec, SuiteEntry]], Sequence[int], str,
                       Callable[[int], None]], list[CellResult]]


def evaluate_cell(spec: PolicySpec, entry: SuiteEntry, seeds: Sequence[int],
                  env_id: str = ENV_ID, cache: ResultsCache | None = None) -> CellResult:
    """One leaderboard cell: ``spec`` on ``entry`` for every seed, through ``cache``.

    A policy that fails (raises, returns NaN or a wrong shape) gives the cell's failed rows
    (:func:`~ieds_gym.evaluation.cache.run_cell`), the same under every runner.
    """
    traces: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    rows = run_cell(evaluate_entry, cache, spec, entry, seeds, env_id, traces=traces,
                    trace_name=spec.name)
    return rows, traces


def serial_cells(cells: Sequence[tuple[PolicySpec, SuiteEntry]], seeds: Sequence[int],
                 env_id: str, done: Callable[[int], None],
                 cache: ResultsCache | None = None) -> list[CellResult]:
    """The cells one after another in this process (the default :data:`CellRunner`)."""
    out = []
    for i, (spec, entry) in enumerate(cells):
        out.append(evaluate_cell(spec, entry, seeds, env_id, cache))
        done(i)
    return out


def run_leaderboard(policies: Sequence[PolicySpec], entries: Sequence[SuiteEntry],
                    seeds: Sequence[int] = EVAL_SEEDS, out_dir: str | Path | None = None,
                    env_id: str = ENV_ID, progress: bool = True,
                    cache: ResultsCache | None = None,
                    run_cells: CellRunner | None = None,
                    fixed: dict[str, dict[str, list[dict[str, Any]]]] | None = None
                    ) -> dict[str, Any]:
    """Evaluate every policy on every entry and seed; aggregate; write the outputs.

    ``policies`` must contain "none" (no compensation) and should contain "qpmr_ffhc"
    (the normalised score's reference). ``run_cells`` runs the (policy, entry) cells (default:
    :func:`serial_cells` in this process, through ``cache``); the outputs do not depend on
    which runner ran them. With ``cache``, finished cells are stored as they come and cached
    ones are not recomputed (:mod:`ieds_gym.evaluation.cache`); a cell whose policy fails is
    marked failed with the reason and the run goes on.
    ``fixed``: per-entry, per-policy rows that are taken as they are instead of run (the
    published table's, :mod:`ieds_gym.evaluation.published`); the policies that were run are
    then marked ``"added": true`` in ``overall``.
    """
    fixed = fixed or {}
    names = [p.name for p in policies]
    if "none" not in names:
        raise ValueError("policies must include 'none' (no compensation): reductions and "
                         "scores are paired against it")
    if len(set(names)) != len(names):
        raise ValueError(f"policy names must be unique: {names}")
    bar = None
    if progress:
        from tqdm import tqdm

        n_fixed = sum(p.name in fixed.get(e.name, {}) for p in policies for e in entries)
        bar = tqdm(total=len(policies) * len(entries) - n_fixed, desc="leaderboard",
                   unit="run")
    t0 = time.perf_counter()
    cells = [(spec, entry) for entry in entries for spec in policies
             if spec.name not in fixed.get(entry.name, {})]

    def done(i: int) -> None:
        if bar is not None:
            bar.set_postfix_str(f"{cells[i][0].name} @ {cells[i][1].name}")
            bar.update(1)

    if run_cells is None:
        results = iter(serial_cells(cells, seeds, env_id, done, cache))
    else:
        results = iter(run_cells(cells, seeds, env_id, done))
    per_entry: dict[str, dict[str, list[dict[str, Any]]]] = {}
    traces: dict[str, dict[str, tuple[np.ndarray, np.ndarray]]] = {}
    for entry in entries:
        rows: dict[str, list[dict[str, Any]]] = {}
        for spec in policies:
            if spec.name in fixed.get(entry.name, {}):
                rows[spec.name] = copy.deepcopy(fixed[entry.name][spec.name])
                continue
            rows[spec.name], trace = next(results)
            traces.setdefault(entry.name, {}).update(trace)
        add_paired_metrics(rows)
        per_entry[entry.name] = rows
    if bar is not None:
        bar.close()
    wall = time.perf_counter() - t0
    result = aggregate(per_entry, policies, entries, seeds, env_id)
    if fixed:
        for o in result["overall"]:
            o["added"] = not all(o["policy"] in fixed.get(e.name, {}) for e in entries)
    if out_dir is not None:
        write_outputs(result, per_entry, policies, entries, Path(out_dir))
        for name, tr in traces.items():
            if name in ("condition1", "sensor_offset"):
                plot_spectra(tr, name, Path(out_dir) / f"spectra_{name}.png")
        write_page(result, out_dir)  # index.html, after the figures it embeds
        write_manifest(out_dir, exclude=["cache"])
    # after writing: the files hold results only, so a re-run (cached or not) is byte-identical
    result["meta"]["wall_s"] = round(wall, 1)
    return result


def aggregate(per_entry: dict[str, dict[str, list[dict[str, Any]]]],
              policies: Sequence[PolicySpec], entries: Sequence[SuiteEntry],
              seeds: Sequence[int], env_id: str) -> dict[str, Any]:
    """The leaderboard result (records per policy, entry and metric, and meta) from the rows."""
    records = []
    for entry in entries:
        for spec in policies:
            rows = per_entry[entry.name][spec.name]
            n_div = sum(r["diverged"] for r in rows)
            for metric, unit in METRICS.items():
                vals = finite([r.get(metric) for r in rows])
                if not vals:
                    continue
                m, lo, hi = mean_ci(vals)
                records.append({
                    "policy": spec.name, "kind": spec.kind, "spec": spec.spec or spec.source,
                    "hash": spec.hash, "scenario": entry.name,
                    "group": entry.group, "metric": metric, "unit": unit, "mean": m,
                    "ci95_low": lo, "ci95_high": hi, "n_seeds": len(vals),
                    "n_diverged": n_div, "seeds": [int(s) for s in seeds], "env_id": env_id,
                    "suite_version": SUITE_VERSION, "package_version": __version__})
    overall = []
    for spec in policies:
        def by_entry(metric: str, name: str = spec.name) -> list[list[float]]:
            return [finite([r.get(metric) for r in per_entry[e.name][name]]) for e in entries]

        scores, red = by_entry("score"), by_entry("Te_pp_reduction_pct")
        n_div = sum(r["diverged"] for e in entries for r in per_entry[e.name][spec.name])
        row = {"policy": spec.name, "kind": spec.kind, "source": spec.source,
               "spec": spec.spec or spec.source, "hash": spec.hash,
               "trained_on": spec.trained_on, "n_diverged": n_div}
        if any(scores):
            row["score_iqm"], row["score_ci95_low"], row["score_ci95_high"] = iqm_ci(scores)
        if any(red):
            row["reduction_iqm"], row["reduction_ci95_low"], row["reduction_ci95_high"] = \
                iqm_ci(red)
        for group in GROUPS:
            fbz = [finite([bearing_z(r) for r in per_entry[e.name][spec.name]])
                   for e in entries if e.group == group]
            if any(fbz):
                key = f"bearing_z_{group}"
                row[f"{key}_iqm"], row[f"{key}_ci95_low"], row[f"{key}_ci95_high"] = \
                    iqm_ci(fbz)
        overall.append(row)
    compared = add_improvement(overall, per_entry, entries)
    failed = [{"policy": spec.name, "scenario": e.name, "reason": rows[0]["reason"]}
              for e in entries for spec in policies
              if (rows := per_entry[e.name][spec.name]) and rows[0].get("failed")]
    meta = {"suite_version": SUITE_VERSION, "package_version": __version__, "env_id": env_id,
            "seeds": [int(s) for s in seeds], "entries": [e.name for e in entries],
            "machine": platform.platform(), "python": platform.python_version(),
            "p_better_vs": compared}
    return {"meta": meta, "records": records, "overall": overall, "failed": failed}


def bearing_z(row: dict[str, Any]) -> float | None:
    """A lane's bearing z-force AC RMS, the mean of shafts 1-3 (N).

    None without them: a diverged lane has no metrics.
    """
    vals: list[float] = []
    for j in (1, 2, 3):
        v = row.get(f"Fb{j}z_ac_rms")
        if v is None or not np.isfinite(v):
            return None
        vals.append(float(v))
    return float(np.mean(vals))


def best_classical(overall: Sequence[dict[str, Any]], key: str = "score_iqm",
                   lower: bool = False) -> str | None:
    """The classical policy with the best ``key`` of its ``overall`` row (the highest score by
    default; ``lower``: the lowest), leaving out QPMR+FFHC, the score's normaliser; None
    without one.
    """
    rows = [o for o in overall if o["kind"] == "classical" and key in o
            and o["policy"] != "qpmr_ffhc"]
    if not rows:
        return None
    return (min if lower else max)(rows, key=lambda o: o[key])["policy"]


#: What :func:`add_improvement` compares: the overall row's key of the aggregate, whether
#: lower is better, the suite group it covers (None: every entry) and a row's value.
IMPROVEMENT: dict[str, tuple[str, bool, str | None, Callable[[dict[str, Any]], Any]]] = {
    "score": ("score_iqm", False, None, lambda r: r.get("score")),
    **{f"bearing_z_{g}": (f"bearing_z_{g}_iqm", True, g, bearing_z) for g in GROUPS},
}


def add_improvement(overall: list[dict[str, Any]],
                    per_entry: dict[str, dict[str, list[dict[str, Any]]]],
                    entries: Sequence[SuiteEntry]) -> dict[str, str]:
    """Add ``p_better_<what>`` (and its ``_ci95_low/high``) to every ``overall`` row, in
    place: :func:`improvement` against the best classical policy, for the score and the
    bearing z-force of each group (:data:`IMPROVEMENT`). Returns the policy each was
    compared with.
    """
    vs = {}
    for what, (key, lower, _, _) in IMPROVEMENT.items():
        ref = best_classical(overall, key, lower)
        if ref is None:
            continue
        vs[what] = ref
        for o in overall:
            if o["policy"] == ref:
                continue
            try:
                p, lo, hi = improvement(per_entry, entries, o["policy"], ref, what)
            except ValueError:  # no seed where both have a value (e.g. a failed policy)
                continue
            o[f"p_better_{what}"], o[f"p_better_{what}_ci95_low"], \
                o[f"p_better_{what}_ci95_high"] = p, lo, hi
    return vs


def improvement(per_entry: dict[str, dict[str, list[dict[str, Any]]]],
                entries: Sequence[SuiteEntry], name: str, ref: str,
                what: str = "score") -> tuple[float, float, float]:
    """(P, low, high): the probability that policy ``name`` does better than ``ref`` on a seed
    of an entry (:func:`~ieds_gym.evaluation.stats.probability_of_improvement`, the seeds
    paired, a diverged run losing), on ``what`` of :data:`IMPROVEMENT` over the entries it
    covers, from the per-entry rows (paired metrics added).

    Raises:
        ValueError: ``what`` unknown, or no seed where both have a value.
    """
    if what not in IMPROVEMENT:
        raise ValueError(f"what = {what!r}: allowed {list(IMPROVEMENT)}")
    _, lower, group, value = IMPROVEMENT[what]
    ents = [e for e in entries if group is None or e.group == group]
    seeds = {e.name: [r["seed"] for r in per_entry[e.name][ref]] for e in ents}
    y = [_signed(per_entry[e.name][ref], seeds[e.name], value, lower) for e in ents]
    x = [_signed(per_entry[e.name][name], seeds[e.name], value, lower) for e in ents]
    return probability_of_improvement(x, y)


def _signed(rows: list[dict[str, Any]], seeds: list[int],
            value: Callable[[dict[str, Any]], Any], lower: bool) -> list[float]:
    """The rows' values in the order of ``seeds``, higher is better (negated when ``lower``);
    -inf for a diverged run, NaN where there is no value (a failed cell).
    """
    by_seed = {r["seed"]: r for r in rows}
    out = []
    for s in seeds:
        r = by_seed[s]
        v = value(r)
        out.append(-math.inf if r["diverged"] else math.nan if v is None
                   else -float(v) if lower else float(v))
    return out


def _fmt(rec: dict[str, Any] | None, digits: int = 2) -> str:
    if rec is None:
        return "-"
    m, lo, hi = rec["mean"], rec["ci95_low"], rec["ci95_high"]
    s = f"{m:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"
    if rec.get("n_diverged"):
        s += f" ({rec['n_diverged']} div.)"
    return s


def _fmt_p(row: dict[str, Any], what: str) -> str:
    """``p_better_<what>`` of an overall row as "0.62 [0.48, 0.75]"; "-" without one."""
    k = f"p_better_{what}"
    if k not in row:
        return "-"
    return f"{row[k]:.2f} [{row[k + '_ci95_low']:.2f}, {row[k + '_ci95_high']:.2f}]"


def trained_on_label(trained_on: str | None) -> str:
    """What a trained policy was trained on, in a word, so that specialists and generalists
    are read apart: "Condition 1" (or another single scenario's name) or "distribution"
    (random operating points or a randomised drive), from a PolicySpec's ``trained_on`` text
    ("<env id>, scenario <name>[, domain randomisation], ..."); "-" for an untrained policy.
    """
    if not trained_on:
        return "-"
    parts = [p.strip() for p in trained_on.split(" (", 1)[0].split(",")]
    scenario = next((p.split(" ", 1)[1] for p in parts if p.startswith("scenario ")), "")
    if scenario == "random" or "domain randomisation" in parts:
        return "distribution"
    return {"condition1": "Condition 1", "": "not recorded"}.get(scenario, scenario)


def markdown(result: dict[str, Any], entries: Sequence[SuiteEntry]) -> str:
    """The leaderboard as Markdown tables."""
    recs = {(r["policy"], r["scenario"], r["metric"]): r for r in result["records"]}
    meta = result["meta"]
    vs = meta.get("p_better_vs", {})
    pols = [o["policy"] for o in result["overall"]]
    lines = [f"# ieds-gym leaderboard (suite {meta['suite_version']}, package "
             f"{meta['package_version']}, {meta['env_id']})", "",
             f"Seeds: {meta['seeds'][0]}-{meta['seeds'][-1]} ({len(meta['seeds'])}); mean "
             "[95 % bootstrap CI] over seeds; metrics from the true electromagnetic torque and "
             "the simulated forces, never from the reward.", "",
             "## Ranking: normalised score (0 = no compensation, 1 = QPMR+FFHC; -1 on an entry "
             "where QPMR+FFHC is worse than none), IQM over all "
             "entries and seeds [95 % stratified bootstrap CI over (entry, seed)]; P(better): "
             "the share of seeds, per entry, on which the policy beats the best classical "
             "policy (a tie counts one half; mean over entries [95 % stratified bootstrap "
             "CI]; 0.5 is a tie)", "",
             "| rank | policy | kind | trained on | score IQM [95 % CI] | Te p-p reduction IQM "
             f"[%] | P(better than {vs.get('score', '-')}) | diverged |",
             "|---|---|---|---|---|---|---|---|"]
    ranked = sorted(result["overall"], key=lambda o: -o.get("score_iqm", -np.inf))
    for i, o in enumerate(ranked, 1):
        sc = (f"{o['score_iqm']:.2f} [{o['score_ci95_low']:.2f}, {o['score_ci95_high']:.2f}]"
              if "score_iqm" in o else "-")
        rd = (f"{o['reduction_iqm']:.1f} [{o['reduction_ci95_low']:.1f}, "
              f"{o['reduction_ci95_high']:.1f}]" if "reduction_iqm" in o else "-")
        name = o["policy"] + (" (new)" if o.get("added") else "")
        lines.append(f"| {i} | {name} | {o['kind']} | {trained_on_label(o.get('trained_on'))} "
                     f"| {sc} | {rd} | {_fmt_p(o, 'score')} | {o['n_diverged']} |")
    if result.get("failed"):
        lines += ["", "## Failed cells (the policy raised or returned invalid actions; no "
                  "metrics)", "", "| policy | entry | reason |", "|---|---|---|"]
        lines += [f"| {f['policy']} | {f['scenario']} | {f['reason']} |"
                  for f in result["failed"]]
    have = [o for o in ranked if any(f"bearing_z_{g}_iqm" in o for g in GROUPS)]
    if have:
        lines += ["", "## Bearing z-force AC RMS per group [N] (mean of shafts 1-3; IQM over "
                  "the group's entries and seeds [95 % stratified bootstrap CI]; lower is "
                  "better; P(lower): the share of seeds on which the policy is below the "
                  "group's best classical policy, as P(better) above)", "",
                  "| policy | kind | trained on | " + " | ".join(GROUPS) + " | "
                  + " | ".join(f"P(lower than {vs.get(f'bearing_z_{g}', '-')}), {g}"
                               for g in GROUPS) + " |",
                  "|---" * (2 * len(GROUPS) + 3) + "|"]
        for o in have:
            cells = [f"{o[k + '_iqm']:.3f} [{o[k + '_ci95_low']:.3f}, {o[k + '_ci95_high']:.3f}]"
                     if k + "_iqm" in o else "-" for k in (f"bearing_z_{g}" for g in GROUPS)]
            cells += [_fmt_p(o, f"bearing_z_{g}") for g in GROUPS]
            lines.append(f"| {o['policy']} | {o['kind']} | "
                         f"{trained_on_label(o.get('trained_on'))} | " + " | ".join(cells) + " |")
    lines += ["", "## Te peak-to-peak reduction vs no compensation [%], per entry", ""]
    lines.append("| policy | " + " | ".join(e.name for e in entries) + " |")
    lines.append("|---" * (len(entries) + 1) + "|")
    for p in pols:
        cells = [_fmt(recs.get((p, e.name, "Te_pp_reduction_pct")), 1) for e in entries]
        lines.append(f"| {p} | " + " | ".join(cells) + " |")
    for e in entries:
        lines += ["", f"## {e.name} ({e.scenario.description or e.scenario.name}; "
                  f"{e.group})", ""]
        cols = ["Te_pp", "Te_ac_rms", "Te_line_f_s", "Te_line_6f_s", "Te_line_12f_s",
                "Fb1z_ac_rms", "Fb2z_ac_rms", "Fb3z_ac_rms", "F_mesh1_ac_rms",
                "F_mesh2_ac_rms", "Te_mean_error", "comp_rms"]
        lines.append("| policy | " + " | ".join(f"{c} [{METRICS[c]}]" for c in cols) + " |")
        lines.append("|---" * (len(cols) + 1) + "|")
        for p in pols:
            cells = [_fmt(recs.get((p, e.name, c)), 3) for c in cols]
            lines.append(f"| {p} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def write_outputs(result: dict[str, Any], per_entry: dict[str, Any],
                  policies: Sequence[PolicySpec], entries: Sequence[SuiteEntry],
                  out: Path) -> None:
    """Write the leaderboard's JSON, Markdown and figures to ``out`` (each atomically)."""
    write_json(out / "leaderboard.json", result, indent=1, sort_keys=True)
    write_text(out / "leaderboard.md", markdown(result, entries))
    write_json(out / "per_seed.json", per_entry, indent=1, sort_keys=True)
    plot_ranking(result, out / "ranking.png")


def plot_ranking(result: dict[str, Any], path: Path) -> None:
    """Write the ranking figure to ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [o for o in result["overall"] if "score_iqm" in o]
    rows.sort(key=lambda o: o["score_iqm"])
    if not rows:
        return
    fig, ax = plt.subplots(figsize=(7, 0.45 * len(rows) + 1.2))
    y = np.arange(len(rows))
    m = np.array([o["score_iqm"] for o in rows])
    lo = m - np.array([o["score_ci95_low"] for o in rows])
    hi = np.array([o["score_ci95_high"] for o in rows]) - m
    ax.barh(y, m, xerr=[lo, hi], color="tab:blue", alpha=0.7, capsize=3)
    ax.set_yticks(y, [o["policy"] for o in rows])
    ax.axvline(0, color="k", lw=0.8)
    ax.axvline(1, color="k", lw=0.8, ls="--")
    ax.set_xlabel("normalised score, IQM with 95 % CI (0 = none, 1 = QPMR+FFHC)")
    fig.tight_layout()
    save_figure(fig, path, dpi=90)
    plt.close(fig)


def plot_spectra(traces: dict[str, tuple[np.ndarray, np.ndarray]], entry: str,
                 path: Path) -> None:
    """Te spectra of every policy beside no compensation (cf. the paper's Fig. 20)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..analysis import metrics

    if "none" not in traces:
        return
    others = [k for k in traces if k != "none"]
    if not others:
        return
    fig, axes = plt.subplots(len(others), 1, figsize=(8, 1.9 * len(others) + 0.6),
                             sharex=True, squeeze=False)
    f0, a0 = metrics.spectrum(*traces["none"])
    keep = (f0 > 1) & (f0 <= 1000)
    for ax, name in zip(axes[:, 0], others, strict=True):
        f, a = metrics.spectrum(*traces[name])
        k = (f > 1) & (f <= 1000)
        ax.semilogy(f0[keep], a0[keep], lw=0.7, color="0.5", label="none")
        ax.semilogy(f[k], a[k], lw=0.7, color="tab:red", label=name)
        ax.set_ylim(1e-4, 2)
        ax.set_ylabel("Te [N·m]")
        ax.legend(fontsize=7, loc="upper right")
    axes[-1, 0].set_xlabel("f [Hz]")
    fig.suptitle(f"Te spectra, {entry}, first seed (cf. paper Fig. 20)", fontsize=9)
    fig.tight_layout()
    save_figure(fig, path, dpi=90)
    plt.close(fig)
