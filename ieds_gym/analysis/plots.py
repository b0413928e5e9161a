"""Figures a drive engineer expects from a run (matplotlib, Agg, imported lazily)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .._io import save_figure
from . import metrics

if TYPE_CHECKING:  # pragma: no cover
    from .simulate import SimulationResult


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _window(result: SimulationResult) -> slice:
    """The summary's metric window (whole electrical periods), else from the settle time."""
    sc = result.scenario
    t0, t1 = result.summary.get("window_s", [sc.settle, None])
    return metrics.whole_period_window(result.signals["t"], metrics.scenario_lines(sc)["f_s"],
                                       t_start=t0, t_end=t1)


#: Most points a line of a figure draws: a figure of 900 px cannot show more, and a record of
#: 12 s holds 120 000 samples (drawing them is most of the cost of a figure).
MAX_POINTS = 2000


def _envelope(x: np.ndarray, y: np.ndarray, peaks_only: bool = False
              ) -> tuple[np.ndarray, np.ndarray]:
    """At most :data:`MAX_POINTS` points that draw like ``(x, y)``: the min and max of each of
    ``MAX_POINTS / 2`` buckets (``peaks_only``: the max, at the bucket's peak, for spectra).
    """
    n_b = MAX_POINTS if peaks_only else MAX_POINTS // 2
    if len(x) <= MAX_POINTS:
        return x, y
    k = len(x) // n_b
    n = k * n_b
    xb, yb = x[:n].reshape(n_b, k), y[:n].reshape(n_b, k)
    rows = np.arange(n_b)
    hi = np.argmax(yb, axis=1)
    if peaks_only:
        return xb[rows, hi], yb[rows, hi]
    lo = np.argmin(yb, axis=1)
    first = np.minimum(lo, hi)
    last = np.maximum(lo, hi)
    idx = np.stack([first, last], axis=1)  # in time order inside each bucket
    return (np.take_along_axis(xb, idx, 1).ravel(), np.take_along_axis(yb, idx, 1).ravel())


def _time_and_spectrum(ax_t, ax_f, t, ys, labels, unit, fmax=1000.0, t_span=0.1,
                       markers: dict[str, float] | None = None) -> None:
    m = t <= t[0] + t_span
    for y, lab in zip(ys, labels, strict=True):
        style = STYLES.get(lab, {"lw": 0.8})
        ax_t.plot(*_envelope(t[m], y[m]), label=lab, **style)
        f, a = metrics.spectrum(t, y)
        k = (f > 1.0) & (f <= fmax)
        ax_f.plot(*_envelope(f[k], a[k], peaks_only=True), label=lab, **style)
    ax_t.set_xlabel("t [s]")
    ax_t.set_ylabel(unit)
    ax_f.set_xlabel("f [Hz]")
    ax_f.set_ylabel(f"amplitude [{unit}]")
    ax_f.set_yscale("log")  # gear-mesh lines sit decades below the current harmonics
    # no minor ticks on the decades: building them was a third of the figures' cost; the
    # decades labelled as plain text (1e-03): typesetting 10^-3 as mathtext was a sixth
    from matplotlib.ticker import LogFormatter, NullLocator  # loaded by now (_plt)

    ax_f.yaxis.set_minor_locator(NullLocator())
    ax_f.yaxis.set_major_formatter(LogFormatter(labelOnlyBase=True))
    top = ax_f.get_ylim()[1]
    ax_f.set_ylim(top * 1e-5, top * 2)
    if markers:
        for name, fr in markers.items():
            if fr <= fmax:
                ax_f.axvline(fr, color="0.7", lw=0.5, ls="--")
                ax_f.text(fr, ax_f.get_ylim()[1] * 0.9, name, fontsize=6, rotation=90)
    ax_t.legend(fontsize=7, loc="upper right")
    ax_f.legend(fontsize=7, loc="upper right")


def plot_run(result: SimulationResult, out: Path, before: SimulationResult | None = None) -> None:
    """Write te.png, currents.png, accelerations.png, mesh_forces.png, bearing_forces.png.

    With ``before`` (an uncompensated run), each panel overlays before and after, in the style
    of the paper's Fig. 20-25.
    """
    plt = _plt()
    sl = _window(result)
    sig = {k: v[sl] for k, v in result.signals.items()}
    bsig = None
    if before is not None:
        bsl = _window(before)
        bsig = {k: v[bsl] for k, v in before.signals.items()}
    t = sig["t"]
    lines = metrics.scenario_lines(result.scenario)
    mk = {k: lines[k] for k in ("f_s", "6f_s", "12f_s", "f_m1", "f_m2")}

    def panel(fname, keys, unit, title, fmax=1000.0):
        fig, axes = plt.subplots(len(keys), 2, figsize=(10, 2.6 * len(keys)), squeeze=False)
        for row, key in enumerate(keys):
            ys, labs = [], []
            if bsig is not None:
                ys.append(bsig[key] if not isinstance(key, tuple) else bsig[key[0]][:, key[1],
                                                                                     key[2]])
                labs.append("without HCC")
            ys.append(sig[key] if not isinstance(key, tuple) else sig[key[0]][:, key[1], key[2]])
            labs.append("with HCC" if bsig is not None else str(key))
            n = min(len(y) for y in ys)
            _time_and_spectrum(axes[row, 0], axes[row, 1], t[:n], [y[:n] for y in ys], labs,
                               unit, fmax=fmax, markers=mk)
            name = key if isinstance(key, str) else f"F_b{key[1] + 1}{'xyz'[key[2]]}"
            axes[row, 0].set_title(name, fontsize=9)
        fig.suptitle(f"{title} — {result.scenario.name}", fontsize=10)
        # fixed margins: tight_layout would draw every figure twice
        fig.subplots_adjust(left=0.09, right=0.98, bottom=0.5 / (2.6 * len(keys)),
                            top=1.0 - 0.45 / (2.6 * len(keys)), wspace=0.25, hspace=0.55)
        save_figure(fig, out / fname, dpi=90)
        plt.close(fig)

    panel("te.png", ["Te"], "N·m", "Electromagnetic torque (cf. paper Fig. 10 / 20)")
    panel("currents.png", ["i_d", "i_q"], "A", "d-q currents (cf. Fig. 21)")
    panel("accelerations.png", ["acc_m", "acc_1", "acc_3", "acc_4"], "rad/s²",
          "Angular accelerations (cf. Fig. 11 / 22)")
    panel("mesh_forces.png", ["F_mesh1", "F_mesh2"], "N", "Dynamic mesh forces (cf. Fig. 12)")
    panel("bearing_forces.png", [("F_bearing", s, 2) for s in range(3)], "N",
          "z-direction bearing forces (cf. Fig. 15 / 25)")
    plot_overview(result, out / "overview.png", before=before)


#: Electrical periods shown by the overview's zoomed panels.
OVERVIEW_PERIODS = 4
#: Line styles: the uncompensated trace grey and wider behind, the compensated one on top.
STYLES: dict[str, dict[str, Any]] = {"without HCC": {"color": "0.55", "lw": 1.4},
                                     "with HCC": {"color": "tab:red", "lw": 0.8}}


def plot_overview(result: SimulationResult, path: Path,
                  before: SimulationResult | None = None) -> None:
    """Te over the whole run (transients such as Condition 2's shock) and, zoomed on
    :data:`OVERVIEW_PERIODS` electrical periods from the metric window's start, Te and the
    stage-1 acceleration, where the ripple itself is visible; speed over the whole run. With
    ``before``, each panel overlays both runs in :data:`STYLES`; every panel has a legend.
    """
    plt = _plt()
    runs = [(before, "without HCC"), (result, "with HCC")] if before is not None else \
        [(result, "no compensation")]
    sc = result.scenario
    f_e = sc.params().motor.pole_pairs * sc.speed_rpm / 60.0
    t0 = result.summary.get("window_s", [sc.settle])[0]
    span = (t0, t0 + OVERVIEW_PERIODS / f_e)
    fig, axes = plt.subplots(4, 1, figsize=(10, 9))
    panels = [("Te", "Te [N·m]", None, "electromagnetic torque, whole run"),
              ("Te", "Te [N·m]", span, f"electromagnetic torque, {OVERVIEW_PERIODS} electrical "
               f"periods from {t0:.2f} s"),
              ("acc_1", "acc_1 [rad/s²]", span, "stage-1 pinion angular acceleration, same "
               "periods"),
              ("speed_rpm", "speed [rpm]", None, "motor speed, whole run")]
    for ax, (key, unit, window, title) in zip(axes, panels, strict=True):
        for run, label in runs:
            if run is None:
                continue
            t, y = run.signals["t"], run.signals[key]
            m = slice(None) if window is None else (t >= window[0]) & (t <= window[1])
            ax.plot(*_envelope(t[m], y[m]), label=label, **STYLES.get(label, {"lw": 0.8}))
        ax.set_ylabel(unit)
        ax.set_title(title, fontsize=9)
        ax.legend(fontsize=7, loc="upper right")
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(f"Overview — {sc.name}", fontsize=10)
    # fixed margins: tight_layout would draw the figure twice
    fig.subplots_adjust(left=0.09, right=0.98, bottom=0.06, top=0.93, hspace=0.45)
    save_figure(fig, path, dpi=90)
    plt.close(fig)
