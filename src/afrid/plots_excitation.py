"""Figures of the experiment design (the paper's Fig. 10); matplotlib is imported here only."""

from __future__ import annotations

import os
from collections.abc import Sequence

import numpy as np

__all__ = ["plot_psd"]


def plot_psd(signals: Sequence[tuple[str, np.ndarray, float]], path: str | os.PathLike) -> None:
    """Welch power spectral density of each ``(label, values, rate)`` on a log scale."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .excitation import excitation_psd

    fig, ax = plt.subplots(figsize=(6, 4))
    try:
        for label, values, rate in signals:
            f, pxx = excitation_psd(values, rate)
            keep = (f > 0) & (f <= min(rate / 2, 5.0 if rate >= 10 else rate / 2))
            ax.semilogy(f[keep], np.maximum(pxx[keep], 1e-12), label=label)
        ax.set_xlabel("Frequency (Hz)")
        ax.set_ylabel("Power spectral density (unit$^2$/Hz)")
        ax.set_title("PRBS power spectral density (Welch)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend()
        fig.tight_layout()
        fig.savefig(path, dpi=120)
    finally:
        plt.close(fig)
