"""Summary figure of a sweep: frequency nadir over the two main axes (matplotlib, Agg).

Kept next to the sweep (and named plotting.py, the only kind of module allowed to import
matplotlib) so that ``dcffr sweep`` needs nothing from the report layer.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pandas as pd

from ..io.files import atomic_write_bytes


def _main_axes(table: pd.DataFrame, names: list[str]) -> list[str]:
    moving = [n for n in names if table[n].nunique() > 1]
    return (moving or names)[:2]


def plot_summary(table: pd.DataFrame, spec, path: Path) -> None:
    """Write a PNG of ``nadir_hz``: heat map over two grid axes (mean over any others),
    a line for one axis, a scatter for samples; failed scenarios are left blank."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    names = [a.name for a in spec.axes]
    fig, ax = plt.subplots(figsize=(6.4, 4.8), dpi=100)
    nadir = table["nadir_hz"].where(table["status"] == "ok")
    main = _main_axes(table, names) if names else []
    others = [n for n in names if n not in main]
    note = f"\n(mean over {', '.join(others)})" if others else ""
    if not main:
        ax.text(0.5, 0.5, f"nadir = {nadir.iloc[0]:.4f} Hz", ha="center", va="center")
        ax.set_axis_off()
    elif spec.method != "grid" and len(main) == 2 and all(
            pd.api.types.is_numeric_dtype(table[m]) for m in main):
        pick = np.arange(len(table))
        if len(pick) > 20000:                     # a readable, quick plot of huge sample sets
            pick = np.random.default_rng(0).choice(len(pick), 20000, replace=False)
        sc = ax.scatter(table[main[0]].to_numpy()[pick], table[main[1]].to_numpy()[pick],
                        c=nadir.to_numpy()[pick], s=6, cmap="viridis")
        fig.colorbar(sc, ax=ax, label="frequency nadir [Hz]")
        ax.set_xlabel(main[0])
        ax.set_ylabel(main[1])
        ax.set_title(f"Frequency nadir, {len(table)} samples")
    elif len(main) == 1 or spec.method != "grid":
        grouped = pd.DataFrame({"x": table[main[0]], "nadir": nadir}).groupby("x", sort=True)["nadir"]
        mean = grouped.mean()
        x = mean.index.to_numpy()
        if pd.api.types.is_numeric_dtype(mean.index):
            ax.plot(x, mean.to_numpy(), marker="o")
        else:
            ax.plot(np.arange(len(x)), mean.to_numpy(), marker="o")
            ax.set_xticks(np.arange(len(x)), [str(v) for v in x])
        ax.set_xlabel(main[0])
        ax.set_ylabel("frequency nadir [Hz]")
        ax.set_title("Frequency nadir" + note, fontsize=10)
        ax.grid(True, alpha=0.3)
    else:
        frame = pd.DataFrame({"x": table[main[0]], "y": table[main[1]], "nadir": nadir})
        grid = frame.pivot_table(index="y", columns="x", values="nadir", aggfunc="mean",
                                 dropna=False, sort=True)
        im = ax.imshow(grid.to_numpy(dtype=float), origin="lower", aspect="auto", cmap="viridis")
        fig.colorbar(im, ax=ax, label="frequency nadir [Hz]")

        def ticks(values, n_max=8):
            pos = np.unique(np.linspace(0, len(values) - 1, min(n_max, len(values))).round().astype(int))
            return pos, [f"{values[p]:.4g}" if isinstance(values[p], (float, np.floating))
                         else str(values[p]) for p in pos]

        xp, xl = ticks(list(grid.columns))
        yp, yl = ticks(list(grid.index))
        ax.set_xticks(xp, xl)
        ax.set_yticks(yp, yl)
        ax.set_xlabel(main[0])
        ax.set_ylabel(main[1])
        ax.set_title("Frequency nadir [Hz]" + note, fontsize=10)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())
