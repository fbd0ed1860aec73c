"""Learning-curve plot (PNG) of a training run."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402 (after choosing the headless backend)


def plot_learning_curve(curve: dict, path: Path, title: str):
    """Training loss per step and validation loss at its steps, log scale, written to ``path``."""
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(curve["step"], curve["train_loss"], lw=0.8, alpha=0.7, label="train (jittered batch)")
    ax.plot(curve["val_step"], curve["val_loss"], "o-", label="validation (held-out grasps)")
    ax.set(xlabel="gradient step", ylabel="MSE on standardised targets", yscale="log", title=title)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
