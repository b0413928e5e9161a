"""Figures a drive engineer expects from a run (matplotlib, Agg, imported lazily)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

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
    f_e = result.scenario.params().motor.pole_pairs * sc.speed_rpm / 60.0
    t0 = result.summary.get("window_s", [sc.settle])[0]
    return metrics.whole_period_window(result.signals["t"], f_e, t_start=t0)


def _time_and_spectrum(ax_t, ax_f, t, ys, labels, unit, fmax=1000.0, t_span=0.1,
                       markers: dict[str, float] | None = None) -> None:
    m = t <= t[0] + t_span
    for y, lab in zip(ys, labels, strict=True):
        ax_t.plot(t[m], y[m], lw=0.8, label=lab)
        f, a = metrics.spectrum(t, y)
        k = (f > 1.0) & (f <= fmax)
        ax_f.plot(f[k], a[k], lw=0.8, label=lab)
    ax_t.set_xlabel("t [s]")
    ax_t.set_ylabel(unit)
    ax_f.set_xlabel("f [Hz]")
    ax_f.set_ylabel(f"amplitude [{unit}]")
    ax_f.set_yscale("log")  # gear-mesh lines sit decades below the current harmonics
    top = ax_f.get_ylim()[1]
    ax_f.set_ylim(top * 1e-5, top * 2)
    if markers:
        for name, fr in markers.items():
            if fr <= fmax:
                ax_f.axvline(fr, color="0.7", lw=0.5, ls="--")
                ax_f.text(fr, ax_f.get_ylim()[1] * 0.9, name, fontsize=6, rotation=90)
    if len(ys) > 1:
        ax_t.legend(fontsize=7)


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
    p = result.scenario.params()  # (not simulate.characteristic_lines: plots is a leaf)
    lines = metrics.characteristic_frequencies(result.scenario.speed_rpm, p.motor.pole_pairs,
                                               p.stage1.z_p, p.stage1.z_g, p.stage2.z_p)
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
        fig.tight_layout()
        fig.savefig(out / fname, dpi=90)
        plt.close(fig)

    panel("te.png", ["Te"], "N·m", "Electromagnetic torque (cf. paper Fig. 10 / 20)")
    panel("currents.png", ["i_d", "i_q"], "A", "d-q currents (cf. Fig. 21)")
    panel("accelerations.png", ["acc_m", "acc_1", "acc_3", "acc_4"], "rad/s²",
          "Angular accelerations (cf. Fig. 11 / 22)")
    panel("mesh_forces.png", ["F_mesh1", "F_mesh2"], "N", "Dynamic mesh forces (cf. Fig. 12)")
    panel("bearing_forces.png", [("F_bearing", s, 2) for s in range(3)], "N",
          "z-direction bearing forces (cf. Fig. 15 / 25)")
    # whole-run overview (shows transients such as Condition 2's shock)
    full = result.signals
    fig, axes = plt.subplots(3, 1, figsize=(10, 7), sharex=True)
    if before is not None:
        axes[0].plot(before.signals["t"], before.signals["Te"], lw=0.5, label="without HCC")
    axes[0].plot(full["t"], full["Te"], lw=0.5, label="with HCC" if before else "Te")
    axes[0].set_ylabel("Te [N·m]")
    axes[0].legend(fontsize=7)
    axes[1].plot(full["t"], full["acc_1"], lw=0.5)
    axes[1].set_ylabel("acc_1 [rad/s²]")
    axes[2].plot(full["t"], full["speed_rpm"], lw=0.5)
    axes[2].set_ylabel("speed [rpm]")
    axes[2].set_xlabel("t [s]")
    fig.tight_layout()
    fig.savefig(out / "overview.png", dpi=90)
    plt.close(fig)
    _ = np  # numpy used by callers through metrics
