"""Figures of the loop analysis: largest stable gain vs delay, Bode and Nyquist of the loop
with its exact delay. Results in, matplotlib figures out (no analysis here)."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from .analysis import StabilityResult  # noqa: E402


def gain_vs_delay(result: StabilityResult) -> Figure:
    """Largest stable total droop gain [MW/Hz] against the total delay [s]."""
    delay = np.array([t for t, _ in result.max_stable_gain])
    gain = np.array([k for _, k in result.max_stable_gain])
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    ax.semilogy(delay, np.where(np.isfinite(gain), gain, np.nan), "o-", label="stability limit")
    ax.axhline(result.gain_mw_per_hz, color="k", ls="--", lw=1, label="scenario gain")
    ax.axvline(result.delay_s, color="grey", ls=":", lw=1, label="scenario delay")
    ax.set_xlabel("total delay [s]")
    ax.set_ylabel("largest stable gain K_it + K_ups [MW/Hz]")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    return fig


def bode(omega_rad_s: np.ndarray, response: np.ndarray) -> Figure:
    """Magnitude and phase of the loop L(jω) e^{-jωτ}."""
    fig, (ax_m, ax_p) = plt.subplots(2, 1, figsize=(6.4, 5.6), sharex=True)
    ax_m.loglog(omega_rad_s, np.abs(response))
    ax_m.axhline(1.0, color="k", lw=0.8)
    ax_m.set_ylabel("|L| [1]")
    ax_p.semilogx(omega_rad_s, np.degrees(np.unwrap(np.angle(response))))
    ax_p.axhline(-180.0, color="k", lw=0.8)
    ax_p.set_ylabel("phase [deg]")
    ax_p.set_xlabel("angular frequency [rad/s]")
    for ax in (ax_m, ax_p):
        ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    return fig


def nyquist(response: np.ndarray) -> Figure:
    """Nyquist curve of the loop (positive and negative frequencies) and the point −1."""
    fig, ax = plt.subplots(figsize=(5.6, 5.6))
    ax.plot(response.real, response.imag, lw=1.2, label="ω > 0")
    ax.plot(response.real, -response.imag, lw=0.8, ls="--", label="ω < 0")
    ax.plot([-1.0], [0.0], "r+", ms=12, mew=2, label="−1")
    ax.set_xlabel("Re L")
    ax.set_ylabel("Im L")
    ax.grid(True, alpha=0.3)
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend()
    fig.tight_layout()
    return fig
