"""A model bound to recorded data: the episodes a recorded environment steps through.

A *model* is a scenario file that describes the plant's structure; a `Recording`
(`delay_env.recording`) holds measured samples on a uniform grid. Binding one to the other
(`bind`) gives a `RecordedEpisode`: the model completed by the data (dt, duration, the initial
function, the input, the measurement) and the observations to step through. The rules:

**Segments.** The complete grid points of a recording form runs between gaps (missing
samples). Each run is a segment: one episode. Estimation never looks into a gap: an episode
starts where its segment's data cover the longest delay the model allows (h_max, from the
unknowns' bounds): its first W = ceil(h_max / dt) + 1 samples are the episode's *recorded past*
(x on [-W dt, 0], its initial function), and t = 0 is the next sample. A model that gives
``[initial]`` says what x was before the first sample (a plant at rest, say): the first segment
then starts at the first sample with that initial function. A segment with no step left is
skipped, and so are its samples.

**Time.** Episode time t starts at 0 at the episode's start; `RecordedEpisode.t_offset` is that
instant on the data's own axis (seconds from the first sample). The model's time-varying parts
(sine or table parameters, the forcing) are read on the data's axis.

**Input.** u comes from the data: the cubic Hermite through the samples (with the measured u'
when the data have it, else the cubic spline's slopes), or each sample held to the next for a
held (piecewise-constant) channel. Before the first sample: the model's ``[input] past`` when
given, else the first sample.

**Measurement.** x' is observed when the data carry it and the model does not say
``[measurement] xdot = false``. The noise level is the model's ``noise_std`` when given (> 0),
else the data's estimate (`Recording.noise`) when it is above 1e-6 of the signal.

**Truth.** An unknown's true value comes from the data's ``truth_<name>`` column, else from the
model's ``[params]``; when some unknown has neither there is no truth (the environment then
rewards a small switching function instead).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from . import core
from .plant import HistoryLookup, Trajectory
from .recording import Recording
from .resources import require_memory
from .scenario_types import Forcing, Initial, InputSpec, Measurement, Param, Scenario
from .signals import InputSignal, pack_signals, param_value, sampled_input, signal_capacity

__all__ = [
    "RecordedEpisode",
    "episode_trajectory",
    "with_values",
    "RecordedPast",
    "Segment",
    "bind",
    "derivative_window",
    "fill_recorded_pasts",
    "find_segments",
    "recorded_past_points",
    "smooth_derivative",
]

#: a noise estimate below this fraction of the signal's RMS counts as noise-free
NOISE_FLOOR = 1e-6
#: the centred differentiator's noise on x', as a fraction of the RMS of x', that its window aims
#: at: a short window, since the estimators average the linearised switching function anyway
DERIVATIVE_NOISE_TARGET = 0.2
#: the longest half-window of the centred differentiator, seconds
MAX_HALF_WINDOW = 0.5
#: the estimators' residual filter on noisy recorded data, seconds: a fit's unknowns are
#: constant, so a longer average of the linearised switching function costs nothing
NOISY_RESIDUAL_FILTER = 0.5


@dataclass(frozen=True, eq=False)
class RecordedPast:
    """x and x' at the W + 1 samples t = -W dt ... 0 before a recorded episode starts.

    Attributes
    ----------
    values, slopes : ndarray, shape (W + 1, n)
    """

    values: np.ndarray
    slopes: np.ndarray

    @property
    def points(self) -> int:
        """W, the steps it spans."""
        return int(self.values.shape[0]) - 1


def recorded_past_points(models: Sequence[dict]) -> int:
    """W of the recorded pasts of a batch of reset models (0 when they have none).

    Raises
    ------
    ValueError
        When the models' recorded pasts differ in length (one batch shares its layout).
    """
    lengths = {m["past"].points if m.get("past") is not None else 0 for m in models}
    if len(lengths) > 1:
        raise ValueError(
            "the models of a batch must share the length of their recorded past "
            f"(got {sorted(lengths)} steps): run episodes of one kind together"
        )
    return lengths.pop() if lengths else 0


def fill_recorded_pasts(
    hist: np.ndarray, models: Sequence[dict], pi: np.ndarray, pf: np.ndarray
) -> None:
    """Store each model's recorded past in its sub-env's history (`core.fill_past`)."""
    for i, m in enumerate(models):
        past = m.get("past")
        if past is not None:
            core.fill_past(hist, i, past.values, past.slopes, pi, pf)


@dataclass(frozen=True)
class Segment:
    """A stretch of complete samples that one episode steps through (grid indices).

    Attributes
    ----------
    index : int
        Its place among the recording's segments.
    window, start, stop : int
        The recorded past is [window, start], t = 0 at `start`, the last sample at stop - 1.
    """

    index: int
    window: int
    start: int
    stop: int

    @property
    def steps(self) -> int:
        """Steps of the episode."""
        return self.stop - 1 - self.start

    @property
    def past_points(self) -> int:
        """W, the steps of recorded past (0: the model's initial function)."""
        return self.start - self.window


def _runs(missing: np.ndarray) -> list[tuple[int, int]]:
    """[a, b) index ranges of consecutive False entries."""
    ok = np.concatenate([[False], ~missing, [False]])
    edges = np.flatnonzero(np.diff(ok.astype(np.int8)))
    return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def past_steps(model: Scenario, dt: float) -> int:
    """W, the recorded past an episode needs: the longest delay the model allows, plus one."""
    return int(math.ceil(model.h_max / dt - 1e-9)) + 1


def find_segments(recording: Recording, model: Scenario) -> tuple[list[Segment], int]:
    """The segments of `recording` for `model`, and the samples no episode uses (complete
    samples of segments too short to step, and the last ones beyond the model's duration)."""
    dt = recording.dt
    W = past_steps(model, dt)
    limit = None
    if math.isfinite(model.duration):
        limit = int(round(model.duration / dt))
    segments, unused = [], 0
    for a, b in _runs(recording.missing):
        given = not segments and a == 0 and model.initial is not None and model.initial.given
        window = a
        start = a if given else a + W
        stop = b if limit is None else min(b, start + limit + 1)
        if stop - 1 - start < 1:
            unused += b - a
            continue
        unused += b - stop
        segments.append(Segment(len(segments), window, start, stop))
    return segments, unused


def smooth_derivative(x: np.ndarray, dt: float, half_width: int) -> np.ndarray:
    """x' of samples x (S, n) by the centred Savitzky-Golay fit (degree 2) over 2 q + 1
    samples, one-sided at the ends; q = 0 or fewer than 3 samples: the cubic spline's slopes."""
    S = x.shape[0]
    if S < 2:
        return np.zeros_like(x)
    if half_width < 1 or S < 3:
        from scipy.interpolate import CubicSpline

        t = dt * np.arange(S)
        return CubicSpline(t, x, axis=0, bc_type="not-a-knot" if S >= 4 else "natural")(t, 1)
    from scipy.signal import savgol_filter

    width = min(2 * half_width + 1, S if S % 2 else S - 1)
    return savgol_filter(x, width, min(2, width - 1), deriv=1, delta=dt, axis=0, mode="interp")


def derivative_window(recording: Recording, noise_std: float) -> float | None:
    """Seconds spanned by the centred differentiator for these data: the shortest window
    whose noise on x' is at most `DERIVATIVE_NOISE_TARGET` of x'; None without noise (the
    cubic spline's slopes, or the estimators' fourth-order difference, need no smoothing).

    For the degree-2 fit of half-width q the noise on x' is sigma sqrt(3 / (q (q+1) (2q+1))) / dt
    (white noise sigma on x); x' is sized by its RMS over the complete samples."""
    dt = recording.dt
    if noise_std <= 0.0:
        return None
    x = recording.x[~recording.missing]
    if x.shape[0] < 5:
        return 2.0 * dt
    q_max = max(1, min(int(MAX_HALF_WINDOW / dt), x.shape[0] // 4))
    rough = smooth_derivative(x, dt, max(1, min(q_max, 5)))
    size = float(np.sqrt(np.mean(rough**2)))
    if not size > 0:
        return 2.0 * dt
    for q in range(1, q_max + 1):
        noise = noise_std * math.sqrt(3.0 / (q * (q + 1) * (2 * q + 1))) / dt
        if noise <= DERIVATIVE_NOISE_TARGET * size:
            return 2.0 * q * dt
    return 2.0 * q_max * dt


def _recorded_past(
    x: np.ndarray, xdot: np.ndarray | None, dt: float, window: float | None, noisy: bool
) -> RecordedPast:
    """The recorded past from its own samples x (W + 1, n) alone (nothing after t = 0): x' the
    measured one or the centred fit's, and on noisy data x the fit's values too (so that x(0)
    and the delayed values it gives carry less of the noise)."""
    q = 0 if window is None else int(round(0.5 * window / dt))
    slopes = xdot.copy() if xdot is not None else smooth_derivative(x, dt, q)
    values = x.copy()
    if noisy and q >= 1 and x.shape[0] >= 3:
        from scipy.signal import savgol_filter

        width = min(2 * q + 1, x.shape[0] if x.shape[0] % 2 else x.shape[0] - 1)
        values = savgol_filter(x, width, min(2, width - 1), axis=0, mode="interp")
    return RecordedPast(values, slopes)


@dataclass(frozen=True, eq=False)
class RecordedEpisode:
    """A model bound to one segment of a recording (see the module docstring).

    Attributes
    ----------
    scenario : Scenario
        The model completed by the data: dt, duration, the initial function, ``[input]`` of
        kind ``"recorded"``, the measurement; unknowns with a truth carry it in ``params``.
    recording : Recording
    segment : Segment
    signal : InputSignal
        u over the segment (and its recorded past), on the episode's time axis.
    past : RecordedPast or None
        x and x' on [-W dt, 0]; None when the model's initial function holds.
    x : ndarray, shape (S+1, n)
        The observations at t_0 ... t_S; `xdot` likewise (None when x' is not observed), `u`,
        `udot` (S+1, p).
    xdot_estimate : ndarray, shape (S+1, n)
        x' as the environment's switching function uses it: observed, or the centred fit.
    truth : ndarray, shape (S+1, U), or None
    t_offset : float
        The episode's t = 0 on the data's axis, seconds.
    derivative_window : float or None
        The centred differentiator's window these data suggest, seconds (None: no noise).
    residual_filter : float
        The estimators' residual filter these data suggest, seconds (0: no noise).
    """

    scenario: Scenario
    recording: Recording
    segment: Segment
    signal: InputSignal
    past: RecordedPast | None
    x: np.ndarray
    xdot: np.ndarray | None
    u: np.ndarray
    udot: np.ndarray
    xdot_estimate: np.ndarray
    truth: np.ndarray | None
    t_offset: float
    derivative_window: float | None
    residual_filter: float = 0.0

    @property
    def steps(self) -> int:
        return self.segment.steps

    @property
    def has_truth(self) -> bool:
        return self.truth is not None

    @functools.cached_property
    def residual_scale(self) -> np.ndarray:
        """RMS of x' over the episode, shape (n,) (1 where it is 0): the switching function's
        scale, for a reward without a truth."""
        scale = np.sqrt(np.mean(self.xdot_estimate**2, axis=0))
        return np.where(scale > 0, scale, 1.0)


def _shift_time(model: Scenario, offset: float) -> tuple[tuple[Param, ...], Forcing | None]:
    """The model's time-varying parameters and forcing read at t + offset."""
    params = []
    for p in model.params:
        if p.kind == "sine":
            p = dataclasses.replace(p, phase=p.phase + p.omega * offset)
        elif p.kind == "table":
            p = dataclasses.replace(p, t=tuple(v - offset for v in p.t))
        params.append(p)
    forcing = model.forcing
    if forcing is not None:
        forcing = dataclasses.replace(forcing, phase=forcing.phase + forcing.omega * offset)
    return tuple(params), forcing


def _truth(model: Scenario, recording: Recording, rows: slice, times: np.ndarray):
    """(S+1, U) true values along the episode, or None when some unknown has none: the data's
    ``truth_<name>`` column, its gaps (an episode log's reset row has none) filled from the
    model's value."""
    columns = []
    for u in model.unknowns:
        if u.kind != "param":
            return None
        p = model.param(u.name)
        known = None if p.kind == "unknown" else np.array([param_value(p, t) for t in times])
        values = recording.truth[u.name][rows] if u.name in recording.truth else known
        if values is None:
            return None
        if known is not None:
            values = np.where(np.isfinite(values), values, known)
        if not np.all(np.isfinite(values)):
            return None
        columns.append(values)
    return np.stack(columns, axis=1) if columns else np.zeros((len(times), 0))


def bind(model: Scenario, recording: Recording, segment: Segment) -> RecordedEpisode:
    """The episode of `segment` of `recording` for `model` (see the module docstring)."""
    p = model.inputs
    dt = recording.dt
    W = segment.past_points
    window = slice(segment.window, segment.stop)
    x_all = recording.x[window]
    offset = segment.start * dt
    measured = recording.xdot is not None and model.measurement.xdot
    noise = model.measurement.noise_std
    if noise <= 0.0:
        scale = np.sqrt(np.mean(recording.x[~recording.missing] ** 2, axis=0))
        noisy = recording.noise > NOISE_FLOOR * np.maximum(scale, 1e-300)
        noise = float(recording.noise[noisy].max()) if noisy.any() else 0.0
    window_seconds = derivative_window(recording, noise)
    half = 0 if window_seconds is None else int(round(0.5 * window_seconds / dt))
    slopes_all = recording.xdot[window] if measured else smooth_derivative(x_all, dt, half)
    u_all = recording.u[window]
    # the model's u before the data only when the data do not cover the past
    past_u = None if W > 0 or model.input.past is None else np.asarray(model.input.past)
    if p > 0:
        udot_all = recording.udot[window] if recording.udot is not None else None
        signal = sampled_input(
            -W * dt, dt, u_all, slopes=udot_all, hold=recording.hold, past=past_u
        )
        udot_all = signal.derivative(dt * np.arange(-W, segment.stop - segment.window - W))
        udot_all = np.asarray(udot_all).reshape(-1, p)
    else:
        signal = sampled_input(0.0, dt, np.zeros((1, 0)))
        udot_all = np.zeros((x_all.shape[0], 0))
    if W > 0:
        past = _recorded_past(
            x_all[: W + 1],
            recording.xdot[window][: W + 1] if measured else None,
            dt,
            window_seconds,
            noise > 0.0,
        )
        # held before -W dt, where no lookup reaches
        initial = Initial(
            past_x=(tuple(float(v) for v in past.values[0]),),
            x0=tuple(float(v) for v in past.values[-1]),
            given=False,
        )
    else:
        past, initial = None, model.initial  # the model's [initial]: the plant before the data
    params, forcing = _shift_time(model, offset)
    steps = segment.steps
    scenario = dataclasses.replace(
        model,
        dt=dt,
        duration=steps * dt,
        params=params,
        forcing=forcing,
        input=InputSpec(kind="recorded", past=None if past_u is None else model.input.past),
        initial=initial,
        measurement=Measurement(xdot=measured, noise_std=noise),
    )
    rows = slice(segment.start, segment.stop)
    times = offset + dt * np.arange(steps + 1)
    here = slice(W, None)
    return RecordedEpisode(
        scenario=scenario,
        recording=recording,
        segment=segment,
        signal=signal,
        past=past,
        x=x_all[here],
        xdot=recording.xdot[rows] if measured else None,
        u=u_all[here],
        udot=udot_all[here],
        xdot_estimate=slopes_all[here],
        truth=_truth(model, recording, rows, times),
        t_offset=offset,
        derivative_window=window_seconds,
        residual_filter=NOISY_RESIDUAL_FILTER if noise > 0.0 else 0.0,
    )


def with_values(scenario: Scenario, theta: np.ndarray) -> Scenario:
    """`scenario` with its unknown parameters set to theta (U,) (constants): a model completed
    by an estimate, to analyse the data at it."""
    values = dict(zip(scenario.unknown_names, np.asarray(theta, dtype=np.float64), strict=True))
    params = tuple(
        Param(p.name, value=float(values[p.name])) if p.name in values else p
        for p in scenario.params
    )
    return dataclasses.replace(scenario, params=params)


def episode_trajectory(ep: RecordedEpisode, theta: np.ndarray) -> Trajectory:
    """The recorded episode as a `Trajectory` (its whole history stored, x' as
    `RecordedEpisode.xdot_estimate`), with the unknowns at theta (U,): the right-hand side,
    its sensitivity and the identifiability analysis evaluated on the data."""
    theta = np.asarray(theta, dtype=np.float64).reshape(-1)
    sc = with_values(ep.scenario, theta)
    S = ep.steps
    capacity = signal_capacity(sc, [ep.signal])
    W = ep.segment.past_points
    require_memory(
        8.0 * 5 * sc.states * (core.ring_size(S + 8) + W + 1),
        f"the stored trajectory of {S:.3g} samples",
        ep.recording.source,
        "",
    )
    pi, pf = core.pack_plant(sc, **capacity._asdict(), history=S + 8, past_points=W)
    hist = np.zeros((core.history_rows(pi), 1, 5, sc.states))
    if ep.past is not None:
        core.fill_past(hist, 0, ep.past.values, ep.past.slopes, pi, pf)
    core.history_fill(
        hist, 0, np.ascontiguousarray(ep.x), np.ascontiguousarray(ep.xdot_estimate), pi, pf
    )
    sig = pack_signals([ep.signal], capacity, sc.inputs)[0]
    work = np.zeros(core.work_size(sc) + len(sc.terms) * sc.states + 2 * sc.states + 16)
    t = sc.dt * np.arange(S + 1)
    if sc.forcing is not None:
        w = (
            np.asarray(sc.forcing.amplitude)[None, :]
            * np.sin(sc.forcing.omega * t + sc.forcing.phase)[:, None]
        )
    else:
        w = np.zeros((S + 1, sc.states))
    truth = np.broadcast_to(theta, (S + 1, theta.size)).copy()
    lookup = HistoryLookup(hist, sig, pi, pf, S, work, ep.signal)
    return Trajectory(sc, t, ep.x, ep.xdot_estimate, ep.u, ep.udot, w, truth, lookup)
