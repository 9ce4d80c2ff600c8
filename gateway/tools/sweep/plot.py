"""``quadvote sweep --plot``: the score over the two parameters that matter most.

"Matter most" is measured: for each swept key, the share of the score's variance
that its values explain (:func:`gateway.tools.sweep.report.explained`, the correlation
ratio). The two keys with the largest shares are the figure's axes; each cell
shows the best (lowest) score of the sets with that pair of values, the other keys
at whatever suits them best, so the figure reads as "with these two fixed, the
best one can do"; the best set's cell is outlined, a pair no set has is grey. With
one swept key the figure is the best score over its values. matplotlib is the
``plot`` extra.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

EXTRA = "pip install 'quadvote[plot]'"


def available() -> bool:
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        return False
    return True


def plot_score(
    path: str | Path,
    keys: tuple[str, ...],
    values: np.ndarray,
    score: np.ndarray,
    shares: np.ndarray,
    best: int,
    title: str,
) -> tuple[str, ...]:
    """Draw the figure to ``path`` (PNG); returns the keys on its axes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    varied = [k for k in range(len(keys)) if np.unique(values[:, k]).size > 1]
    ranked = sorted(varied, key=lambda k: (-shares[k], k))[:2]
    fig, ax = plt.subplots(figsize=(7.5, 5.5), dpi=110)
    try:
        if len(ranked) == 2:
            _heatmap(fig, ax, keys, values, score, shares, ranked, best)
        elif len(ranked) == 1:
            _line(ax, keys, values, score, shares, ranked[0], best)
        else:
            ax.text(0.5, 0.5, "one parameter set: nothing varies", ha="center", va="center")
            ax.set_axis_off()
        ax.set_title(title, fontsize=10)
        fig.tight_layout()
        tmp = Path(path).with_name(f".{Path(path).name}.tmp.png")
        fig.savefig(tmp)
        tmp.replace(path)
    finally:
        plt.close(fig)
    return tuple(keys[k] for k in ranked)


def _best_by(groups: np.ndarray, score: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    uniq, inverse = np.unique(groups, axis=0, return_inverse=True)
    best = np.full(len(uniq), np.inf)
    np.minimum.at(best, inverse.reshape(-1), score)
    return uniq, best


def _heatmap(
    fig: Any,
    ax: Any,
    keys: tuple[str, ...],
    values: np.ndarray,
    score: np.ndarray,
    shares: np.ndarray,
    ranked: list[int],
    best: int,
) -> None:
    kx, ky = ranked
    xs = np.unique(values[:, kx])
    ys = np.unique(values[:, ky])
    pairs, low = _best_by(values[:, [kx, ky]], score)
    grid = np.full((ys.size, xs.size), np.nan)
    for (x, y), s in zip(pairs, low, strict=True):
        grid[np.searchsorted(ys, y), np.searchsorted(xs, x)] = s
    ax.set_facecolor("0.9")  # a pair no set has
    mesh = ax.imshow(grid, origin="lower", aspect="auto", cmap="viridis_r")
    if grid.size <= 144:  # small enough to read: every cell's score
        mid = np.nanmin(grid) + 0.5 * (np.nanmax(grid) - np.nanmin(grid))
        for (r, c), s in np.ndenumerate(grid):
            if np.isfinite(s):
                ax.text(c, r, f"{s:.3g}", ha="center", va="center", fontsize=7,
                        color="white" if s > mid else "black")  # fmt: skip
    ax.set_xticks(range(xs.size), [f"{v:g}" for v in xs], rotation=45 if xs.size > 8 else 0)
    ax.set_yticks(range(ys.size), [f"{v:g}" for v in ys])
    ax.set_xlabel(f"{keys[kx]} (explains {shares[kx]:.0%} of the score's variance)")
    ax.set_ylabel(f"{keys[ky]} ({shares[ky]:.0%})")
    bx = np.searchsorted(xs, values[best, kx])
    by = np.searchsorted(ys, values[best, ky])
    from matplotlib.patches import Rectangle

    ax.add_patch(Rectangle((bx - 0.5, by - 0.5), 1, 1, fill=False, edgecolor="red", linewidth=2.5,
                           label=f"best: set {best}"))  # fmt: skip
    ax.legend(loc="upper right", fontsize=8)
    fig.colorbar(mesh, ax=ax, label="best score (lower is better)")


def _line(
    ax: Any,
    keys: tuple[str, ...],
    values: np.ndarray,
    score: np.ndarray,
    shares: np.ndarray,
    k: int,
    best: int,
) -> None:
    xs, low = _best_by(values[:, [k]], score)
    ax.plot(xs[:, 0], low, marker="o")
    ax.plot([values[best, k]], [score[best]], marker="*", color="red", markersize=14,
            linestyle="none", label=f"best: set {best}")  # fmt: skip
    ax.set_xlabel(f"{keys[k]} (explains {shares[k]:.0%} of the score's variance)")
    ax.set_ylabel("best score (lower is better)")
    ax.legend(fontsize=8)
    ax.grid(True, alpha=0.3)


__all__ = ["EXTRA", "available", "plot_score"]
