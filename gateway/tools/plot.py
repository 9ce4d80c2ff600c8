"""The paper's figures of a replay, one PNG per variable (``quadvote replay --plot``).

Oliveira & Galvão, "A four-signal voting algorithm for aircraft redundant sensors",
§4 shows its test in figures: the four inputs (its Fig. 2), the miscompare
indications (Fig. 3), the validities with the voted value and its quality (Fig. 4).
``STEM.VAR.png`` draws the same from a replay's per-variable CSV, which holds the
inputs the voter saw beside its outputs, in three panels on one time axis:

* the four inputs in the variable's unit, each drawn dotted where its input validity
  was 0 (the frame said invalid, or the sensor timed out);
* the voted and the faded value, with the quality (0..4) on the right-hand axis;
* the fault reasons of each lane as a raster: input invalid, instantaneous
  miscompare, persistent miscompare, out of range, flagged, oscillation, and out of
  the vote (consolidated validity 0).

A variable none of whose sensors ever sent is not drawn (the replay's summary says
so in one line). matplotlib is an optional extra (``pip install 'quadvote[plot]'``);
without it :func:`available` is False and the replay says so in one line. Drawing
uses the non-interactive Agg backend: no display is needed.
"""

from __future__ import annotations

import csv
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

#: the raster's rows per lane: (label, column prefix, inverted), in drawing order
REASONS = (
    ("input invalid", "v", True),
    ("instantaneous", "inst", False),
    ("miscompare", "miscompare", False),
    ("range", "range", False),
    ("flagged", "flagged", False),
    ("oscillation", "osc", False),
    ("out of the vote", "valid", True),
)
_REASON_COLORS = ("#9e9e9e", "#f4a261", "#d62828", "#7b2cbf", "#2a9d8f", "#e9c46a", "#264653")
_LANE_COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red")
#: the raster keeps at most this many columns (a longer run is binned: any in a bin shows)
RASTER_COLUMNS = 4000


def available() -> bool:
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        return False
    return True


def read_cycles(path: str | Path) -> dict[str, np.ndarray]:
    """A per-cycle CSV (the ``quadvote vote`` columns) as one array per column."""
    with open(path, newline="") as f:
        reader = csv.reader(f)
        head = next(reader)
        rows = np.array([[float(c) for c in row] for row in reader if row], dtype=float)
    rows = rows.reshape(-1, len(head))
    return {name: rows[:, j] for j, name in enumerate(head)}


def _lanes(data: dict[str, np.ndarray], name: str) -> np.ndarray:
    return np.stack([data[f"{name}{i}"] for i in range(1, 5)], axis=1)


def reason_raster(d: dict[str, np.ndarray]) -> np.ndarray:
    """(4 * len(REASONS), n) bool: row ``lane * len(REASONS) + r`` is reason r of the lane."""
    rows = []
    for i in range(1, 5):
        for _, prefix, inverted in REASONS:
            x = d[f"{prefix}{i}"] != 0
            rows.append(~x if inverted else x)
    return np.array(rows, dtype=bool).reshape(4 * len(REASONS), -1)


def _binned(raster: np.ndarray, columns: int) -> np.ndarray:
    n = raster.shape[1]
    if n <= columns:
        return raster
    edges = np.linspace(0, n, columns + 1).astype(np.int64)
    return np.logical_or.reduceat(raster, edges[:-1], axis=1)


def plot_variable(
    csv_path: str | Path, out_stem: str | Path, variable: str, unit: str = ""
) -> Path:
    """Draw the figure of one variable from its replay CSV; returns the PNG written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap

    from gateway.files.logs.write import atomic_output

    d = read_cycles(csv_path)
    t = d["t"]
    label = f"{variable} ({unit})" if unit else variable
    fig, (a_in, a_vote, a_why) = plt.subplots(
        3, 1, figsize=(11, 9), sharex=True, gridspec_kw={"height_ratios": [3, 3, 3]}
    )
    x, valid_in = _lanes(d, "s"), _lanes(d, "v") != 0
    for i in range(4):
        good = np.where(valid_in[:, i], x[:, i], np.nan)
        bad = np.where(valid_in[:, i], np.nan, x[:, i])
        a_in.plot(t, good, color=_LANE_COLORS[i], lw=1.1, label=f"signal {i + 1}")
        a_in.plot(t, bad, color=_LANE_COLORS[i], lw=1.0, ls=":")
    a_in.set(ylabel=label, title=f"{variable}: the four inputs (dotted: input validity 0)")
    a_in.grid(alpha=0.3)
    a_in.legend(loc="upper right", fontsize=8, ncol=4)

    a_vote.plot(t, d["voted"], color="black", lw=1.4, label="voted")
    a_vote.plot(t, d["faded"], color="tab:orange", lw=1.1, ls="--", label="faded")
    a_vote.set(ylabel=label, title=f"{variable}: voted and faded values, quality")
    a_vote.grid(alpha=0.3)
    a_q = a_vote.twinx()
    a_q.step(t, d["quality"], where="post", color="tab:purple", lw=1.0, alpha=0.7)
    a_q.set_ylim(-0.3, 4.3)
    a_q.set_yticks([0, 1, 2, 3, 4])
    a_q.set_ylabel("quality", color="tab:purple")
    lines = a_vote.get_legend_handles_labels()
    a_vote.legend(*lines, loc="upper right", fontsize=8)

    raster = _binned(reason_raster(d), RASTER_COLUMNS)
    k = len(REASONS)
    codes = np.zeros(raster.shape, dtype=np.int8)  # 0: none, r + 1: reason r
    for row in range(raster.shape[0]):
        codes[row][raster[row]] = row % k + 1
    cmap = ListedColormap(["white", *_REASON_COLORS])
    t0, t1 = (float(t[0]), float(t[-1])) if t.size else (0.0, 1.0)
    a_why.imshow(
        codes, aspect="auto", interpolation="nearest", cmap=cmap, vmin=0, vmax=k,
        extent=(t0, t1 if t1 > t0 else t0 + 1.0, 4 * k - 0.5, -0.5),
    )  # fmt: skip
    a_why.set_yticks(
        [lane * k + r for lane in range(4) for r in range(k)],
        [f"{lane + 1}: {name}" for lane in range(4) for name, _, _ in REASONS],
        fontsize=6,
    )
    for lane in range(1, 4):
        a_why.axhline(lane * k - 0.5, color="black", lw=0.6)
    a_why.set(title=f"{variable}: why each signal is out of the vote", xlabel="t (s)")
    fig.tight_layout()
    path = Path(f"{out_stem}.{variable}.png")
    with atomic_output(path, binary=True) as f:
        fig.savefig(f, format="png", dpi=100)
    plt.close(fig)
    return path


def variable_units(config: Any, db: Any) -> dict[str, str]:
    """Each variable's unit: its first sensor's value signal's unit in the DBC ("" if none)."""
    from gateway.canbus.dbc import find_message, find_signal

    out = {}
    for var in config.variables:
        sensor = var.sensors[0]
        m = find_message(db, sensor.message)
        sig = None if m is None else find_signal(m, sensor.value)
        out[var.name] = (sig.unit or "") if sig is not None else ""
    return out


def plot_replay(summary: Any, out_stem: str | Path, config: Any, db: Any) -> list[Path]:
    """The figure of every variable of a replay whose sensors sent at all."""
    units = variable_units(config, db)
    silent = set(summary.silent_variables)  # the summary says so in one line
    return [
        plot_variable(summary.outputs[f"csv:{v.name}"], out_stem, v.name, units[v.name])
        for v in config.variables
        if v.name not in silent
    ]


#: the logs a fleet's figure shows at most (the worst ones)
FLEET_SHOWN = 40


def plot_fleet(
    path: str | Path, logs: Sequence[str], below: Sequence[dict[str, float]], title: str
) -> int:
    """The fleet's logs ranked by their time below quality 4, the worst on top, each bar
    split by variable (``below[i]``: log i's seconds per variable); returns the logs shown.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from gateway.files.logs.write import atomic_output

    totals = [sum(b.values()) for b in below]
    order = sorted(range(len(logs)), key=lambda i: (-totals[i], i))[:FLEET_SHOWN]
    names = list(dict.fromkeys(n for b in below for n in b))  # the config's order
    fig, ax = plt.subplots(figsize=(10, 1.6 + 0.32 * max(1, len(order))))
    cmap = plt.get_cmap("tab20")
    rows = list(range(len(order)))[::-1]  # the worst at the top
    left = np.zeros(len(order))
    for k, name in enumerate(names):
        width = np.array([below[i].get(name, 0.0) for i in order])
        if width.any():
            ax.barh(rows, width, left=left, color=cmap(k % 20), label=name, height=0.7)
        left += width
    ax.set_yticks(rows, [logs[i] for i in order], fontsize=8)
    ax.set_xlabel("time below quality 4 (s), added up over the variables")
    more = len(logs) - len(order)
    ax.set_title(title + (f" (the {len(order)} worst of {len(logs)})" if more else ""))
    ax.grid(axis="x", alpha=0.3)
    if names and left.any():
        ax.legend(loc="lower right", fontsize=7, ncol=2)
    fig.tight_layout()
    with atomic_output(Path(path), binary=True) as f:
        fig.savefig(f, format="png", dpi=110)
    plt.close(fig)
    return len(order)
