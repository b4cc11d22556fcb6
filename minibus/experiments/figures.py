"""Figures laid out like the paper's Figures 4-8 (matplotlib, Agg backend).

Dopamine (δreg) is green, expected reward (v) blue; time in seconds; dashed lines mark
the stimulus onset (ST) and the reward (RT). ``draw(result, path)`` picks the layout.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

GREEN = "#2ca02c"
BLUE = "#1f77b4"
ACTION_COLOURS = ["#9467bd", "#d62728", "#17becf", "#ff7f0e", "#8c564b", "#e377c2",
                  "#7f7f7f", "#bcbd22", "#1f77b4", "#2ca02c"]


def _trace_panel(ax, t, dreg, v, st, rt, title):
    ax.plot(t, dreg, color=GREEN, lw=1.4, label="dopamine δreg")
    ax.plot(t, v, color=BLUE, lw=1.2, label="expected reward v")
    ax.axvline(st, color="grey", ls="--", lw=0.8)
    ax.axvline(rt, color="grey", ls=":", lw=0.8)
    ax.axhline(0, color="black", lw=0.5)
    ax.set_title(title, fontsize=10)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("level (a.u.)")
    ax.grid(alpha=0.3)


def anticipation(result, path: Path) -> None:
    curves = result.series["curves"]
    st, rt = result.series["st"], result.series["rt"]
    rounds = sorted(curves)
    fig, axes = plt.subplots(2, 2, figsize=(11, 7), sharey=True, squeeze=False)
    for ax, r, letter in zip(axes.flat, rounds, "abcdefgh"):
        c = curves[r]
        _trace_panel(ax, c["t"], c["dreg"], c["v"], st, rt, f"({letter}) Round {r}")
    for ax in list(axes.flat)[len(rounds):]:
        ax.axis("off")
    axes.flat[0].legend(loc="upper right", fontsize=8)
    fig.suptitle(f"Anticipation: stimulus at {st:g} s, reward at {rt:g} s")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _two(result, path: Path, names, titles, suptitle) -> None:
    curves = result.series["curves"]
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2), sharey=True)
    for ax, name, title in zip(axes, names, titles):
        c = curves[name]
        _trace_panel(ax, c["t"], c["dreg"], c["v"], c["st"], c["rt"], title)
    axes[0].legend(loc="upper right", fontsize=8)
    fig.suptitle(suptitle)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def timing(result, path: Path) -> None:
    curves = result.series["curves"]
    names = ("early", "late", "on_time")
    titles = ("(a) Reward earlier than expected", "(b) Reward later than expected",
              "(c) Control: reward on time")
    fig, axes = plt.subplots(1, 3, figsize=(16, 4.2), sharey=True)
    for ax, name, title in zip(axes, names, titles):
        c = curves[name]
        _trace_panel(ax, c["t"], c["dreg"], c["v"], c["st"], c["rt"], title)
        ax.axvline(c["expected"], color="red", ls="-.", lw=0.8, label="expected reward time")
    axes[0].legend(loc="upper right", fontsize=8)
    fig.suptitle("Dynamic stimuli and rewards (test rounds, no learning)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def users(result, path: Path) -> None:
    _two(result, path, ("friendly", "unfriendly"),
         ("(a) Friendly user (caress)", "(b) Unfriendly user (hit)"),
         "Learning to avoid negative situations (last training round)")


def selection(result, path: Path, config) -> None:
    s = result.series
    sits = result.metrics["situations"]
    t, curves = s["t"], s["curves"]
    n = len(sits)
    cols = 5 if n > 8 else max(1, n)
    rows = int(np.ceil(n / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 2.6 * rows), sharex=True,
                             sharey=True, squeeze=False)
    letters = "abcdefghijklmnopqrstuvwxyz"
    for i, (ax, sit) in enumerate(zip(axes.flat, sits)):
        for a, name in enumerate(config.action_names):
            ax.plot(t, curves[i, a], lw=1.1, color=ACTION_COLOURS[a % len(ACTION_COLOURS)],
                    label=f"{name}")
        ax.axvline(s["stimulus_time"], color="grey", ls="--", lw=0.7)
        ax.axvline(s["reward_time"], color="grey", ls=":", lw=0.7)
        label = letters[i] if i < len(letters) else str(i + 1)
        mark = "" if sit["correct"] else " ✗"
        ax.set_title(f"({label}) {' + '.join(sit['deficits'])}{mark}", fontsize=8)
        ax.grid(alpha=0.3)
        if i % cols == 0:
            ax.set_ylabel("dopamine δreg")
        if i >= n - cols:
            ax.set_xlabel("time (s)")
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    axes.flat[0].legend(fontsize=7, loc="upper right")
    fig.suptitle(f"Dopamine per motivation in each situation "
                 f"({result.metrics['correct']}/{result.metrics['total']} correct)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def wellbeing(result, path: Path) -> None:
    wb = result.metrics["wellbeing"]
    steps = np.arange(1, len(wb) + 1)
    fig, ax = plt.subplots(figsize=(9, 4))
    ax.plot(steps, wb, color=GREEN, lw=1.5, label="well-being")
    ax.axhline(result.metrics["mean_60_300"], color="grey", ls="--", lw=0.8,
               label=f"mean after step 60: {result.metrics['mean_60_300']:.1f}")
    ax.set_ylim(0, 100)
    ax.set_xlabel("time step (s)")
    ax.set_ylabel("well-being (0-100)")
    ax.set_title("Well-being regulation with the trained dopamine model")
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def draw(result, path: Path, config) -> None:
    path = Path(path)
    if result.name == "selection":
        selection(result, path, config)
    else:
        globals()[result.name](result, path)
