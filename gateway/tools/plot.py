"""The paper's figures of a replay, per variable, as PNG (``quadvote replay --plot``).

Oliveira & Galvão, "A four-signal voting algorithm for aircraft redundant sensors",
§4 shows its test in figures; these are drawn the same way from a replay's outputs:

* ``STEM.VAR.inputs.png``: the four inputs as the gateway decoded them (its Fig. 2);
* ``STEM.VAR.miscompare.png``: instantaneous and persistent miscompare per signal
  (its Fig. 3);
* ``STEM.VAR.validity.png``: the consolidated validities, with the voted value and
  its quality (its Fig. 4);
* ``STEM.VAR.voted.png``: the voted value beside the faded one.

matplotlib is an optional extra (``pip install 'quadvote[plot]'``); without it
:func:`available` is False and the replay says so in one line. Drawing uses the
non-interactive Agg backend: no display is needed.
"""

from __future__ import annotations

import csv
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np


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


def plot_variable(
    csv_path: str | Path,
    out_stem: str | Path,
    variable: str,
    inputs: np.ndarray | None = None,
    input_t: np.ndarray | None = None,
) -> list[Path]:
    """Draw the four figures of one variable; returns the PNG paths written.

    ``inputs``/``input_t``: the decoded sensor values (n, 4) and their cycle times (the
    per-cycle CSV has the outputs only); without them the inputs figure is left out.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from gateway.files.logs.write import atomic_output

    d = read_cycles(csv_path)
    t = d["t"]
    written: list[Path] = []
    colors = ("tab:blue", "tab:orange", "tab:green", "tab:red")

    def save(fig: Any, suffix: str) -> None:
        path = Path(f"{out_stem}.{variable}.{suffix}.png")
        with atomic_output(path, binary=True) as f:
            fig.savefig(f, format="png", dpi=110)
        plt.close(fig)
        written.append(path)

    if inputs is not None and input_t is not None:
        fig, ax = plt.subplots(figsize=(10, 4.2))
        for i in range(4):
            ax.plot(input_t, inputs[:, i], color=colors[i], lw=1.1, label=f"signal {i + 1}")
        ax.set(title=f"{variable}: the four inputs", xlabel="t (s)", ylabel=variable)
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
        fig.tight_layout()
        save(fig, "inputs")

    inst, mis = _lanes(d, "inst"), _lanes(d, "miscompare")
    fig, axes = plt.subplots(4, 1, figsize=(10, 6.5), sharex=True)
    for i, ax in enumerate(axes):
        ax.step(t, inst[:, i] + 2.2, where="post", color=colors[i], lw=1.0)
        ax.step(t, mis[:, i], where="post", color="black", lw=1.2)
        ax.set_yticks([0, 1, 2.2, 3.2], ["0", "1", "0", "1"], fontsize=7)
        ax.set_ylim(-0.3, 3.5)
        ax.set_ylabel(f"signal {i + 1}", fontsize=8)
        ax.grid(alpha=0.3)
    axes[0].set_title(
        f"{variable}: instantaneous (upper, colour) and persistent (lower, black) miscompare"
    )
    axes[-1].set_xlabel("t (s)")
    fig.tight_layout()
    save(fig, "miscompare")

    valid = _lanes(d, "valid")
    fig, axes = plt.subplots(6, 1, figsize=(10, 7.5), sharex=True)
    for i in range(4):
        axes[i].step(t, valid[:, i], where="post", color=colors[i], lw=1.2)
        axes[i].set_ylim(-0.2, 1.2)
        axes[i].set_yticks([0, 1])
        axes[i].set_ylabel(f"valid {i + 1}", fontsize=8)
        axes[i].grid(alpha=0.3)
    axes[4].plot(t, d["voted"], color="black", lw=1.2)
    axes[4].set_ylabel("voted", fontsize=8)
    axes[4].grid(alpha=0.3)
    axes[5].step(t, d["quality"], where="post", color="tab:purple", lw=1.2)
    axes[5].set_ylim(-0.3, 4.3)
    axes[5].set_yticks([0, 1, 2, 3, 4])
    axes[5].set_ylabel("quality", fontsize=8)
    axes[5].grid(alpha=0.3)
    axes[0].set_title(f"{variable}: consolidated validities, voted value and quality")
    axes[-1].set_xlabel("t (s)")
    fig.tight_layout()
    save(fig, "validity")

    fig, ax = plt.subplots(figsize=(10, 4.2))
    ax.plot(t, d["voted"], color="black", lw=1.4, label="voted")
    ax.plot(t, d["faded"], color="tab:orange", lw=1.1, ls="--", label="faded")
    ax.set(title=f"{variable}: voted and faded", xlabel="t (s)", ylabel=variable)
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    save(fig, "voted")
    return written


class InputTrace:
    """The decoded sensor values at each step (for the inputs figure), kept per variable.

    One (4,) row per step and variable: a replay of an hour at 100 Hz keeps 360 000
    rows of 4 floats per variable (11 MB); kept only when ``--plot`` asks for it.
    """

    def __init__(self, names: Sequence[str]) -> None:
        self.names = list(names)
        self.t: list[float] = []
        self.values: list[np.ndarray] = []

    def add(self, t: float, values: np.ndarray) -> None:
        self.t.append(t)
        self.values.append(np.array(values, dtype=float))

    def of(self, v: int) -> tuple[np.ndarray, np.ndarray]:
        x = np.array([row[v] for row in self.values]).reshape(-1, 4)
        return x, np.array(self.t)


def plot_replay(trace: InputTrace, outputs: dict[str, str], out_stem: str | Path) -> list[Path]:
    """Every variable's figures of one replay (``outputs``: its summary's files)."""
    written: list[Path] = []
    for v, name in enumerate(trace.names):
        x, t = trace.of(v)
        written += plot_variable(outputs[f"csv:{name}"], out_stem, name, x, t)
    return written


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
