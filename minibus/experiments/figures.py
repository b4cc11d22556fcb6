"""Figures laid out like the paper's Figures 4-8 (matplotlib, Agg backend).

Dopamine (δreg) is green, expected reward (v) blue; time in seconds; dashed lines mark
the stimulus onset (ST) and the reward (RT). ``draw(result, path)`` picks the layout;
habituation and adaptation (not in the paper) follow the same conventions.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

GREEN = "#2ca02c"
BLUE = "#1f77b4"
ACTION_COLOURS = [
    "#9467bd",
    "#d62728",
    "#17becf",
    "#ff7f0e",
    "#8c564b",
    "#e377c2",
    "#7f7f7f",
    "#bcbd22",
    "#1f77b4",
    "#2ca02c",
]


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
    for ax in list(axes.flat)[len(rounds) :]:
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
    titles = ("(a) Reward earlier than expected", "(b) Reward later than expected", "(c) Control: reward on time")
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
    _two(
        result,
        path,
        ("friendly", "unfriendly"),
        ("(a) Friendly user (caress)", "(b) Unfriendly user (hit)"),
        "Learning to avoid negative situations (last training round)",
    )


def selection(result, path: Path, config):
    s = result.series
    sits = result.metrics["situations"]
    t, curves = s["t"], s["curves"]
    n = len(sits)
    cols = 5 if n > 8 else max(1, n)
    rows = int(np.ceil(n / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 2.6 * rows), sharex=True, sharey=True, squeeze=False)
    for i, (ax, sit) in enumerate(zip(axes.flat, sits)):
        for a, name in enumerate(config.action_names):
            ax.plot(t, curves[i, a], lw=1.1, color=ACTION_COLOURS[a % len(ACTION_COLOURS)], label=f"{name}")
        ax.axvline(s["stimulus_time"], color="grey", ls="--", lw=0.7)
        ax.axvline(s["reward_time"], color="grey", ls=":", lw=0.7)
        label = panel_label(i)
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
    fig.suptitle(
        f"Dopamine per motivation in each situation ({result.metrics['correct']}/{result.metrics['total']} correct)"
    )
    fig.tight_layout(rect=(0, 0, 1, title_room(fig, rows)))
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return fig


def panel_label(i: int) -> str:
    """The label of panel ``i`` (0-based): a .. z, then aa, ab, ... (never a number)."""
    letters = "abcdefghijklmnopqrstuvwxyz"
    label = ""
    i += 1
    while i > 0:
        i, r = divmod(i - 1, 26)
        label = letters[r] + label
    return label


def title_room(fig, rows: int) -> float:
    """The top of the panels' area, in figure fractions, leaving the suptitle its own line."""
    height = fig.get_figheight()  # inches; the title needs about 0.45 in whatever the rows
    return max(0.5, 1.0 - 0.45 / height)


def wellbeing(result, path: Path) -> None:
    """Fig. 8: the well-being of the robot run over its steps (with the action it ran
    below); beside it, with baselines, the mean well-being of every policy and user."""
    wb = result.metrics["wellbeing"]
    base = result.metrics.get("baselines")
    steps = np.arange(len(wb))
    running = result.series.get("running") or []
    if base is None:
        fig, axes = plt.subplots(2, 1, figsize=(9, 4.6), height_ratios=[4, 1], sharex=True)
        ax, lane = axes
    else:
        fig = plt.figure(figsize=(14, 4.6))
        grid = fig.add_gridspec(2, 2, width_ratios=[3, 2], height_ratios=[4, 1])
        ax = fig.add_subplot(grid[0, 0])
        lane = fig.add_subplot(grid[1, 0], sharex=ax)
        bars = fig.add_subplot(grid[:, 1])
    ax.plot(steps, wb, color=GREEN, lw=1.5, label="well-being")
    ax.axhline(
        result.metrics["mean_60_300"],
        color="grey",
        ls="--",
        lw=0.8,
        label=f"mean after step 60: {result.metrics['mean_60_300']:.1f}",
    )
    ax.set_ylim(0, 100)
    ax.set_ylabel("well-being (0-100)")
    ax.set_title(
        f"Well-being regulation with the trained dopamine model (the runtime, seed "
        f"{result.metrics.get('run_seed', '?')})",
        fontsize=10,
    )
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right")
    plt.setp(ax.get_xticklabels(), visible=False)
    actions = sorted({a for a in running if a != "idle"})
    for i, a in enumerate(actions):
        xs = [s for s, r in zip(steps, running) if r == a]
        lane.scatter(xs, [i] * len(xs), marker="|", s=60, color=ACTION_COLOURS[i % len(ACTION_COLOURS)])
    lane.set_yticks(range(len(actions)), actions, fontsize=8)
    lane.set_ylim(-0.5, max(len(actions), 1) - 0.5)
    lane.set_xlabel("time step (s)")
    if base is not None:
        users = list(base["users"])
        policies = list(base["users"][users[0]])
        width = 0.8 / len(policies)
        colours = [GREEN, "#7f7f7f", "#ff7f0e", BLUE]
        for j, pol in enumerate(policies):
            means = [base["users"][u][pol]["mean"] for u in users]
            stds = [base["users"][u][pol]["std"] for u in users]
            x = np.arange(len(users)) + (j - (len(policies) - 1) / 2) * width
            bars.bar(x, means, width, yerr=stds, capsize=3, label=pol, color=colours[j % len(colours)])
        bars.set_xticks(np.arange(len(users)))
        bars.set_xticklabels([f"{u} user" for u in users])
        bars.set_ylim(0, 100)
        bars.set_ylabel(f"mean well-being, steps {60}-{len(wb)}")
        bars.set_title(f"Baselines, {len(base['seeds'])} seeds (mean ± sd)", fontsize=10)
        bars.grid(alpha=0.3, axis="y")
        bars.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def habituation(result, path: Path) -> None:
    curves = result.series["curves"]
    a_names = result.series["names"]
    window = result.series["window"]
    titles = {
        "congruent": "(a) Congruent: the same stimulus again",
        "inconsistent": "(b) Inconsistent: another stimulus's reward first",
        "control": "(c) Control: the repeat outside the memory",
    }
    fig, axes = plt.subplots(1, 3, figsize=(16, 4.2), sharey=True)
    for ax, (name, title) in zip(axes, titles.items()):
        ep, ep0 = curves[name]["with"], curves[name]["without"]
        a, first = ep["tested"], ep["first"]
        t = ep["t"]
        ax.plot(
            t,
            ep0["dreg"][:, a],
            color=GREEN,
            lw=1.0,
            ls="--",
            alpha=0.6,
            label=f"δreg {a_names[a]}, no reward memory (φ = 1)",
        )
        ax.plot(t, ep["dreg"][:, a], color=GREEN, lw=1.5, label=f"δreg {a_names[a]}")
        ax.plot(t, ep["v"][:, a], color=BLUE, lw=1.2, label=f"expected reward v {a_names[a]}")
        if first != a:
            ax.plot(t, ep["dreg"][:, first], color="#7f7f7f", lw=1.0, label=f"δreg {a_names[first]}")
        ax.axvspan(ep["rt"], ep["rt"] + window, color="#ffdd99", alpha=0.4, label=f"reward memory ({window:g} s)")
        for x, ls in ((ep["st"], "--"), (ep["rt"], ":"), (ep["onset"], "--"), (ep["rt2"], ":")):
            ax.axvline(x, color="grey", ls=ls, lw=0.8)
        ax.axhline(0, color="black", lw=0.5)
        r = result.metrics[name]["ratio"]
        ax.set_title(f"{title}\nrepeat/first-exposure peak = {r:.2f}", fontsize=10)
        ax.set_xlabel("time (s)")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("level (a.u.)")
    axes[1].legend(loc="upper left", fontsize=7)
    fig.suptitle("Habituation φ: dopamine at a repeated onset inside the 30 s memory of a reward")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def adaptation(result, path: Path) -> None:
    s = result.series
    m = result.metrics
    M, choices, group, names = s["motivation"], s["choices"], s["group"], s["names"]
    n_ext = s["extinction_rounds"]
    rounds = np.arange(M.shape[0])
    fig = plt.figure(figsize=(14, 7.5))
    grid = fig.add_gridspec(2, 2, height_ratios=[1.4, 1])
    ax = fig.add_subplot(grid[0, :])
    for g in group:
        ax.plot(rounds, M[:, g], lw=1.5, color=ACTION_COLOURS[g % len(ACTION_COLOURS)], label=f"motivation {names[g]}")
    ax.axvspan(0, n_ext, color="#f4cccc", alpha=0.4, label=f"{m['action']} pays nothing")
    ax.axvspan(n_ext, rounds[-1], color="#d9ead3", alpha=0.4, label=f"{m['action']} pays again (shown alone)")
    for phase, off in (("extinction", 0), ("recovery", n_ext)):
        for key, ls in (("rounds_to_motivation", "--"), ("rounds_to_choice", ":")):
            r = m[phase][key]
            if r is not None:
                ax.axvline(off + r, color="black", ls=ls, lw=0.8)
    chosen = choices >= 0
    ys = np.array([M[i + 1, c] if c >= 0 else 0.0 for i, c in enumerate(choices)])
    cols = [ACTION_COLOURS[c % len(ACTION_COLOURS)] for c in choices[chosen]]
    ax.scatter(np.arange(1, len(choices) + 1)[chosen], ys[chosen], s=6, c=cols, alpha=0.6)
    ax.set_xlabel("round")
    ax.set_ylabel("motivation M (a.u.)")
    ax.set_title(
        "(a) Motivation and choice per round (dots: the action chosen); dashed: "
        "motivation crosses, dotted: choice changes"
    )
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right", fontsize=8)
    ax2 = fig.add_subplot(grid[1, 0])
    curves = s["curves"]
    for i, r in enumerate(sorted(curves)):
        c = curves[r]
        shade = 0.35 + 0.65 * (i + 1) / max(1, len(curves))
        ax2.plot(c["t"], c["dreg"], color=GREEN, alpha=shade, lw=1.2, label=f"δreg round {r}")
        ax2.plot(c["t"], c["v"], color=BLUE, alpha=shade, lw=1.0)
    ax2.axvline(s["st"], color="grey", ls="--", lw=0.8)
    ax2.axvline(s["rt"], color="grey", ls=":", lw=0.8)
    ax2.axhline(0, color="black", lw=0.5)
    ax2.set_title(f"(b) {m['action']} while it pays nothing (green δreg, blue v)", fontsize=10)
    ax2.set_xlabel("time (s)")
    ax2.grid(alpha=0.3)
    if curves:
        ax2.legend(fontsize=7, loc="upper right")
    ax3 = fig.add_subplot(grid[1, 1])
    labels = list(m["extinction"]["choices"])
    x = np.arange(len(labels))
    for j, phase in enumerate(("extinction", "recovery")):
        ax3.bar(
            x + (j - 0.5) * 0.4,
            [m[phase]["choices"][k] for k in labels],
            0.4,
            label=phase,
            color=["#cc4125", "#6aa84f"][j],
        )
    ax3.set_xticks(x)
    ax3.set_xticklabels(labels)
    ax3.set_ylabel("rounds")
    ax3.set_title("(c) Choices per phase", fontsize=10)
    ax3.legend(fontsize=8)
    ax3.grid(alpha=0.3, axis="y")
    fig.suptitle(f"Adaptation: {m['action']} stops paying, then pays again")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def draw(result, path: Path, config) -> None:
    path = Path(path)
    if result.name == "selection":
        selection(result, path, config)
    else:
        globals()[result.name](result, path)
