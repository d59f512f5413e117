"""
Draw the decision guide's picture, ``docs/_static/diagnosis.png``: the diagnosis's questions and what each answer
leads to, with the command. The advice and the commands come from ``sb3_tedqn.instability``, the rules that
``sb3-tedqn diagnose`` applies, so the picture says what the command says.

    python docs/figures/diagnosis_flow.py            (rewrites docs/_static/diagnosis.png)
"""

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from sb3_tedqn.instability import ADVICE
from sb3_tedqn.zoo.hyperparams import RECOMMENDED_SETTING

OUT = Path(__file__).resolve().parents[1] / "_static" / "diagnosis.png"
ENV = "ENV"

QUESTION = dict(boxstyle="round,pad=0.6", facecolor="#eef3fb", edgecolor="#2a5caa", linewidth=1.5)
ANSWER = dict(boxstyle="round,pad=0.6", facecolor="#f1f8ee", edgecolor="#3c8a2e", linewidth=1.5)
START = dict(boxstyle="round,pad=0.6", facecolor="#fdf6e3", edgecolor="#a07a10", linewidth=1.5)


def command(verdict: str) -> str:
    """The advice's command, a long one over two lines as a shell would take it."""
    return ADVICE[verdict].command(ENV).replace(" -params", " \\\n      -params")


def recommended_command() -> str:
    """The command of the setting to adopt without the diagnosis, over two lines."""
    return f"sb3-tedqn train --algo tedqn --env {ENV} \\\n      --setting {RECOMMENDED_SETTING}"


def labels() -> dict[str, str]:
    """The text of each box of the picture."""
    return {
        "recommended": "Not going to diagnose? The recommended setting\n"
        f"(TEDQN, LayerNorm, λ = 0.2)\n$ {recommended_command()}",
        "start": "Your DQN run, saved or to be trained\n$ sb3-tedqn diagnose PATH   (or --env ENV)",
        "values": "1. Does its held-out max Q end above\nthe bound r_max / (1 − γ) on any seed?\n"
        "(shaped reward: values predicted > 2 × returns obtained)",
        "score": "2. Does its evaluated score reach\nthe threshold and then fall back\nto the floor?",
        "over_bound": f"TEDQN with its defaults\n$ {command('over_bound')}",
        "falls_back": f"TEDQN with LayerNorm\n$ {command('falls_back')}",
        "stable": f"Keep DQN (LayerNorm costs it nothing)\n$ {command('stable')}",
    }


def draw(out: Path = OUT) -> Path:
    fig, ax = plt.subplots(figsize=(12, 6.2))
    ax.set_xlim(0, 12)
    ax.set_ylim(0, 6.2)
    ax.axis("off")

    def box(x, y, text, style, ha="center", **kwargs):
        ax.text(x, y, text, ha=ha, va="center", fontsize=10.5, bbox=style, multialignment="center", **kwargs)

    def arrow(x0, y0, x1, y1, label=None, label_at=None):
        ax.annotate("", xy=(x1, y1), xytext=(x0, y0), arrowprops=dict(arrowstyle="-|>", color="#444", lw=1.4))
        if label:
            lx, ly = label_at or ((x0 + x1) / 2, (y0 + y1) / 2)
            ax.text(lx, ly, label, ha="center", va="center", fontsize=10, fontweight="bold", color="#444",
                    bbox=dict(boxstyle="round,pad=0.15", facecolor="white", edgecolor="none"))  # fmt: skip

    text = labels()
    box(3.2, 5.65, text["start"], START, family="monospace")
    box(6.6, 5.55, text["recommended"], START, ha="left", family="monospace")
    box(3.2, 4.2, text["values"], QUESTION)
    box(3.2, 2.35, text["score"], QUESTION)
    box(6.6, 4.2, text["over_bound"], ANSWER, ha="left", family="monospace")
    box(6.6, 2.35, text["falls_back"], ANSWER, ha="left", family="monospace")
    box(3.2, 0.65, text["stable"], ANSWER, family="monospace")
    arrow(3.2, 5.2, 3.2, 4.85)
    arrow(5.55, 4.2, 6.45, 4.2, "yes")
    arrow(3.2, 3.55, 3.2, 2.95, "no", (3.45, 3.25))
    arrow(4.6, 2.35, 6.45, 2.35, "yes")
    arrow(3.2, 1.8, 3.2, 1.15, "no", (3.45, 1.5))
    fig.subplots_adjust(left=0, right=1, bottom=0, top=1)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


if __name__ == "__main__":
    print(draw(Path(sys.argv[1]) if len(sys.argv) > 1 else OUT))
