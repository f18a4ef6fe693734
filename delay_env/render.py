"""``render_mode="rgb_array"``: a figure of the state, the estimate and the truth so far."""

from __future__ import annotations

import numpy as np

from .scenario_types import Scenario

#: points kept per series; older ones are thinned by half when full (bounded memory)
MAX_POINTS = 4000


class Trace:
    """What the figure shows, kept only when rendering is on."""

    def __init__(self, scenario: Scenario):
        self.t: list[float] = []
        self.x: list[np.ndarray] = []
        self.estimate: list[np.ndarray] = []
        self.truth: list[np.ndarray] = []

    def append(self, obs, estimate, info) -> None:
        self.t.append(float(obs["t"][0]))
        self.x.append(np.array(obs["x"]))
        self.estimate.append(np.array(estimate, dtype=np.float64))
        self.truth.append(np.array(info["truth"]))
        if len(self.t) > MAX_POINTS:
            for series in (self.t, self.x, self.estimate, self.truth):
                del series[::2]


def render_trace(trace: Trace | None, scenario: Scenario) -> np.ndarray:
    """An RGB image (H, W, 3) uint8: x(t) above, estimates against truths below."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.4, 4.8), dpi=100)
    canvas = FigureCanvasAgg(fig)
    ax_x, ax_h = fig.subplots(2, 1, sharex=True)
    if trace is not None and trace.t:
        t = np.asarray(trace.t)
        ax_x.plot(t, np.asarray(trace.x))
        est, tru = np.asarray(trace.estimate), np.asarray(trace.truth)
        for k, name in enumerate(scenario.unknown_names):
            (line,) = ax_h.plot(t, est[:, k], label=f"{name} estimate")
            ax_h.plot(t, tru[:, k], "--", color=line.get_color(), label=f"{name} truth")
        if scenario.unknown_names:
            ax_h.legend(loc="best", fontsize="small")
    ax_x.set_ylabel("x")
    ax_h.set_ylabel("estimate")
    ax_h.set_xlabel("t [s]")
    ax_x.set_title(scenario.name)
    fig.tight_layout()
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[..., :3].copy()
