"""Rendering of the envs: the recent electromagnetic torque and its spectrum as an RGB frame.

matplotlib is imported inside :func:`render_frame` (rendering is optional).
"""

from __future__ import annotations

import numpy as np

RENDER_HISTORY = 2000  # control periods of Te kept for render() (0.2 s)


class TeHistory:
    """The last :data:`RENDER_HISTORY` samples of Te of each of N lanes (a shift register)."""

    def __init__(self, n: int, length: int = RENDER_HISTORY):
        self.h = np.zeros((n, length))
        self.count = np.zeros(n, np.int64)

    def clear(self, lanes: int | np.ndarray | slice) -> None:
        """Forget the history of ``lanes`` (a new episode)."""
        self.count[lanes] = 0

    def push(self, i: int, te: np.ndarray) -> None:
        """Append the samples ``te`` (N·m) of lane ``i`` (none: a lane that ran no period)."""
        h = self.h[i]
        n = len(te)
        if n == 0:
            return
        if n >= len(h):
            h[:] = te[-len(h):]
        else:
            h[:-n] = h[n:]
            h[-n:] = te
        self.count[i] = min(self.count[i] + n, len(h))

    def recent(self, i: int) -> np.ndarray:
        """The samples of lane ``i`` kept so far, oldest first."""
        return self.h[i, self.h.shape[1] - self.count[i]:]


def render_frame(te: np.ndarray, control_period: float, speed_rpm: float, pole_pairs: int,
                 title: str) -> np.ndarray:
    """An RGB frame (H, W, 3) uint8: the recent Te trace and its amplitude spectrum."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg  # imported here: optional
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.4, 4.8), dpi=100)
    canvas = FigureCanvasAgg(fig)
    ax1, ax2 = fig.subplots(2, 1)
    n = len(te)
    t_ms = np.arange(n) * control_period * 1e3
    ax1.plot(t_ms, te, lw=0.8)
    ax1.set_xlabel("time in the window (ms)")
    ax1.set_ylabel("Te (N·m)")
    ax1.set_title(title, fontsize=9)
    if n >= 8:
        from scipy.signal import get_window

        win = np.asarray(get_window("hann", n))  # periodic Hann, as the metrics use
        amp = 2.0 * np.abs(np.fft.rfft((te - te.mean()) * win)) / win.sum()
        f = np.fft.rfftfreq(n, control_period)
        keep = f <= 1500.0
        ax2.plot(f[keep], amp[keep], lw=0.8)
        fs = pole_pairs * speed_rpm / 60.0
        for h in (1, 6, 12):
            ax2.axvline(h * fs, color="0.6", ls=":", lw=0.8)
    ax2.set_xlabel("frequency (Hz); dotted: 1, 6, 12 x f_s")
    ax2.set_ylabel("|Te| line (N·m)")
    fig.tight_layout()
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[:, :, :3].copy()


__all__ = ["RENDER_HISTORY", "TeHistory", "render_frame"]
