"""The paper's figures 2-7 and 9-12, regenerated with Algorithm A on the built-in examples.

Drakunov, Perruquetti, Richard and Belkoura (2006), section 8. The published figures are
known here by their captions; each PNG carries the paper's caption and the settings that
produced it:

- Example 1 (eq. 62, law 63): Algorithm A with the paper's explicit Euler-and-sign step and
  L = 0.3, the plant integrated by explicit Euler as in the paper; initial estimates 0.8
  (Figures 2 and 3) and 1.2 (Figure 4).
- Example 2 (eqs. 64-66) and Example 3 (eqs. 72-73): Algorithm A with its defaults
  (implicit sign step, normalised gains), the plant by RK4.

    $ delay-id figures --out figures/
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["make_figures", "FIGURES"]

#: (number, file stem, caption) of every figure, in the paper's order
FIGURES = (
    (2, "fig02_example1_delta", "Figure 2: Example 1. Delta."),
    (
        3,
        "fig03_example1_h_from_0.8",
        "Figure 3: Example 1. Plot of h^ for the initial estimate (0.8) below the actual delay.",
    ),
    (
        4,
        "fig04_example1_h_from_1.2",
        "Figure 4: Example 1. Plot of h^ for the initial estimate (1.2) above the actual delay.",
    ),
    (5, "fig05_example2_h1", "Figure 5: Estimation of delay h1."),
    (6, "fig06_example2_h2", "Figure 6: Estimation of delay h2."),
    (7, "fig07_example2_delta", "Figure 7: Delta."),
    (9, "fig09_example3_delta1", "Figure 9: The switching function Delta1."),
    (10, "fig10_example3_delta2", "Figure 10: The switching function Delta2."),
    (11, "fig11_example3_a", "Figure 11: The parameter estimate a^."),
    (12, "fig12_example3_h", "Figure 12: The delay estimate h^."),
)

#: Example 1's settings: the paper's explicit algorithm (63) with L = 0.3, Euler simulation
EXAMPLE1 = {"params": {"gain": 0.3, "discretization": "explicit"}, "method": "euler"}


def _pretty(caption: str) -> str:
    """The caption with the paper's symbols (matplotlib mathtext)."""
    return (
        caption.replace("h^", r"$\hat h$")
        .replace("a^", r"$\hat a$")
        .replace("Delta1", r"$\Delta_1$")
        .replace("Delta2", r"$\Delta_2$")
        .replace("Delta", r"$\Delta$")
        .replace("h1", r"$h_1$")
        .replace("h2", r"$h_2$")
    )


def _save(
    path: Path,
    t: np.ndarray,
    y: np.ndarray,
    *,
    caption: str,
    settings: str,
    ylabel: str,
    truth: np.ndarray | None = None,
) -> Path:
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    ax.plot(t, y, lw=1.0, color="C0", label="estimate" if truth is not None else None)
    if truth is not None:
        ax.plot(t, truth, "k--", lw=1.0, label="actual value")
        ax.legend(fontsize=8, loc="best")
    ax.set_xlabel("t (s)")
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    ax.set_title(settings, fontsize=8)
    fig.text(0.5, 0.015, _pretty(caption), ha="center", va="bottom", fontsize=10)
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def _run(
    scenario: str,
    *,
    guess: dict[str, float] | None = None,
    params: dict[str, Any] | None = None,
    method: str = "rk4",
):
    from .runner import run_batch

    return run_batch(scenario, "algorithm_a", [0], params=params or {}, guess=guess, method=method)


def make_figures(out_dir) -> list[Path]:
    """Regenerate the paper's figures 2-7 and 9-12 as PNG files in `out_dir`.

    Returns
    -------
    list of Path
        The files written, in the order of `FIGURES`.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    caption = {num: (stem, text) for num, stem, text in FIGURES}
    files: list[Path] = []

    def save(num: int, t, y, settings: str, ylabel: str, truth=None) -> None:
        stem, text = caption[num]
        files.append(
            _save(
                out / f"{stem}.png",
                t,
                y,
                caption=text,
                settings=settings,
                ylabel=ylabel,
                truth=truth,
            )
        )

    # Example 1: x' = -0.5 x + x(t - h), h = 1; (63) with L = 0.3, Euler
    ex1 = "Example 1, eq. (63): Algorithm A, explicit sign step, L = 0.3, Euler, dt = 0.001 s"
    low = _run("example1", guess={"h": 0.8}, params=EXAMPLE1["params"], method=EXAMPLE1["method"])
    high = _run("example1", guess={"h": 1.2}, params=EXAMPLE1["params"], method=EXAMPLE1["method"])
    save(2, low.times, low.residuals[:, 0, 0], ex1 + r", $\hat h(0) = 0.8$", r"$\Delta$")
    save(3, low.times, low.estimates[:, 0, 0], ex1, r"$\hat h$ (s)", truth=low.truths[:, 0, 0])
    save(4, high.times, high.estimates[:, 0, 0], ex1, r"$\hat h$ (s)", truth=high.truths[:, 0, 0])

    # Example 2: x' = a x(t - h1) + b u(t - h2); (66) with Algorithm A's defaults
    ex2 = "Example 2, eq. (66): Algorithm A (defaults), smooth random input, seed 0, RK4"
    b2 = _run("example2")
    save(5, b2.times, b2.estimates[:, 0, 0], ex2, r"$\hat h_1$ (s)", truth=b2.truths[:, 0, 0])
    save(6, b2.times, b2.estimates[:, 0, 1], ex2, r"$\hat h_2$ (s)", truth=b2.truths[:, 0, 1])
    save(7, b2.times, b2.residuals[:, 0, 0], ex2, r"$\Delta$")

    # Example 3: y1' = a y1 + y2(t - h), y2' = a y2 - y1(t - h); a and h from 0 and 0
    ex3 = "Example 3, eq. (73): Algorithm A (defaults), a and h from 0, RK4"
    b3 = _run("example3")
    col = {name: c for c, name in enumerate(b3.unknowns)}
    save(9, b3.times, b3.residuals[:, 0, 0], ex3, r"$\Delta_1$")
    save(10, b3.times, b3.residuals[:, 0, 1], ex3, r"$\Delta_2$")
    save(
        11,
        b3.times,
        b3.estimates[:, 0, col["a"]],
        ex3,
        r"$\hat a$",
        truth=b3.truths[:, 0, col["a"]],
    )
    save(
        12,
        b3.times,
        b3.estimates[:, 0, col["h"]],
        ex3,
        r"$\hat h$ (s)",
        truth=b3.truths[:, 0, col["h"]],
    )
    return files
