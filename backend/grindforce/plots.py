"""Figures (matplotlib, Agg backend): kept out of the pure core."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def _labels(units: str):
    return ("force (dN)", "correction (counts)") if units == "thesis" else ("force (N)", "correction (mm)")


def pass_plot(result, path, title: str = ""):
    """Reference and measured force above the correction, like the thesis' response figures."""
    f_label, u_label = _labels(result.units)
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True, gridspec_kw={"height_ratios": [2, 1]})
    ax1.plot(result.t, result.r, color="0.2", lw=1.2, label="desired r")
    ax1.plot(result.t, result.y, color="tab:blue", lw=1.0, ls="--", label="measured y")
    if np.any(np.isfinite(result.psi)):
        ax1.plot(result.t, result.psi, color="tab:orange", lw=0.8, alpha=0.7, label="predicted psi")
    ax1.set_ylabel(f_label)
    ax1.legend(loc="upper right", fontsize=8)
    ax1.grid(alpha=0.3)
    ax2.plot(result.t, result.u, color="0.3", lw=1.0, label="correction u")
    if np.any(result.d != 0):
        ax2.plot(result.t, result.d, color="tab:red", lw=0.8, label="disturbance d")
    ax2.set_ylabel(u_label)
    ax2.set_xlabel("time (s)")
    ax2.legend(loc="upper right", fontsize=8)
    ax2.grid(alpha=0.3)
    m = result.metrics
    if title or m:
        sub = f"RMS error {m.get('rms_error', float('nan')):.3g}, steady-state {m.get('steady_state_error', float('nan')):.3g}"
        fig.suptitle(f"{title}\n{sub}" if title else sub, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
