"""Plots of a :class:`tuning.Result` (matplotlib, Agg backend; each writes a file and
returns its path - nothing is shown)."""
from __future__ import annotations

import os

import numpy as np


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def loss_history(result, path):
    """Loss (and soft objective) per iteration, rejected steps marked."""
    plt = _plt()
    h = result.history
    it = [e["iteration"] for e in h]
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.semilogy(it, [max(e["loss"], 1e-300) for e in h], label="loss")
    ax.semilogy(it, [max(e["objective"], 1e-300) for e in h], "--", label="objective")
    rej = [e for e in h if not e["accepted"]]
    if rej:
        ax.semilogy([e["iteration"] for e in rej], [max(e["loss"], 1e-300) for e in rej], "rx", label="rejected")
    ax.set_xlabel("iteration")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return os.fspath(path)


def goals_before_after(result, path, stat: str = "cvar90"):
    """Bar chart of each goal's held-out ``stat``: baseline vs tuned."""
    plt = _plt()
    v = result.verification
    names = list(v["tuned"]["goals"])
    x = np.arange(len(names))
    fig, ax = plt.subplots(figsize=(6, 3.5))
    if "baseline" in v:
        ax.bar(x - 0.2, [v["baseline"]["goals"][k][stat] for k in names], 0.4, label="design")
    ax.bar(x + 0.2, [v["tuned"]["goals"][k][stat] for k in names], 0.4, label="tuned")
    ax.set_xticks(x, names, rotation=20)
    ax.set_ylabel(stat)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return os.fspath(path)


def sample_histograms(result, path, goal: str):
    """Per-sample held-out histogram of ``goal``: baseline vs tuned."""
    plt = _plt()
    v = result.verification
    fig, ax = plt.subplots(figsize=(6, 3.5))
    for label in ("baseline", "tuned"):
        if label in v:
            ax.hist(v[label]["goals"][goal]["samples"], bins=20, alpha=0.6, label=label)
    ax.set_xlabel(goal)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return os.fspath(path)
