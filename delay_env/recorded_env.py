"""Delay identification on recorded data: the environment contract of `DelayIdEnv`, stepping
through a file's samples instead of a simulation.

A model (a scenario file of the plant's structure) and one or more data files give the
episodes (`delay_env.recorded`): each stretch of complete samples between gaps is one episode,
whose observations are the file's samples, one per step, and whose action is the agent's
estimate of the unknowns, as in `DelayIdEnv`. `RecordedVectorEnv` steps several files, or one
file with several seeds (and so several guesses), at once.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from . import core
from .data_files import DataError
from .env import (
    action_space_for,
    as_action,
    model_for,
    observation_keys,
    observation_space_for,
    parse_reset_options,
    reset_mask,
    resolve_scenario,
    seed_generators,
)
from .jit import kernel
from .plant import draw_guesses
from .recorded import RecordedEpisode, bind, find_segments
from .recording import Recording, load_recording
from .resources import history_cause, require_memory
from .scenario import ScenarioError
from .scenario_types import Scenario
from .signals import pack_signals, signal_capacity

__all__ = ["RecordedEnv", "RecordedVectorEnv", "load_data", "recording_for"]


def recording_for(model: Scenario, data, columns: Mapping[str, str] | None = None) -> Recording:
    """The recording of `data` (a path, or a `Recording`) for `model`: read with the model's
    sizes, its unknowns' truth columns, and its ``[data]`` settings (columns, grid, hold,
    gap); `columns` (role -> the file's column name) overrides the model's mapping."""
    if isinstance(data, Recording):
        return data
    if data is None:
        if model.data is None:
            raise ScenarioError(
                model.origin,
                "data",
                "the model names no data file: give one "
                '(data=FILE, or a [data] table with file = "...")',
            )
        data = model.data.file
    spec = model.data
    mapping = dict(spec.columns) if spec is not None else {}
    mapping.update(columns or {})
    dt = spec.dt if spec is not None and spec.dt is not None else None
    if dt is None and np.isfinite(model.dt):
        dt = model.dt
    return load_recording(
        os.fspath(data),
        states=model.states,
        inputs=model.inputs,
        unknowns=[u.name for u in model.unknowns if u.kind == "param"],
        columns=mapping or None,
        dt=dt,
        hold=spec.hold if spec is not None else "auto",
        gap=spec.gap if spec is not None else 1.5,
    )


def load_data(model: Scenario, data=None, columns=None) -> list[Recording]:
    """One recording per data file: `data` a path, a `Recording`, or a sequence of them
    (None: the model's ``[data] file``)."""
    if data is None or isinstance(data, (str, os.PathLike, Recording)):
        data = [data]
    recordings = [recording_for(model, item, columns) for item in data]
    if not recordings:
        raise ValueError("data: no data file given")
    steps = {rec.dt for rec in recordings}
    if len(steps) > 1:
        raise DataError(
            recordings[1].source,
            "t",
            f"its step {recordings[1].dt:g} s differs from "
            f"{recordings[0].source}'s {recordings[0].dt:g} s; give the model a dt "
            "(or [data] dt) to put them on one grid",
        )
    return recordings


@kernel()
def _step_histories(idx, ks, xs, slopes, thetas, hist, sigs, pi, pf, out, work):
    """For each sub-env idx[a]: store its sample ks[a] (x = xs[a], x' = slopes[a]) in its
    history, then Delta(t_k, theta_a) (32) at its action thetas[a] into out[a] (n,)."""
    n = xs.shape[1]
    U = thetas.shape[1]
    width = sigs.shape[1]
    dt = pf[core.float_segment(pi, core.FS_SCAL)]
    pv = np.empty(max(core.packed_dim(pi, core.D_P_), 1))
    delta = np.empty(n)
    jac = np.empty((n, max(U, 1)))
    sflat = sigs.reshape(-1)
    tflat = thetas.reshape(-1)
    dflat = slopes.reshape(-1)
    for a in range(idx.shape[0]):
        i = idx[a]
        k = ks[a]
        core.history_push(hist, i, k, xs[a], slopes[a], slopes[a], pi, pf)
        core.residual_and_jacobian_at(
            k * dt,
            k,
            hist,
            i,
            sflat,
            i * width,
            pi,
            pf,
            tflat,
            a * U,
            dflat,
            a * n,
            pv,
            delta,
            jac,
            work,
            0,
        )
        for comp in range(n):
            out[a, comp] = delta[comp]


class _Histories:
    """The core's arrays of the sub-envs whose episodes have a recorded past of W steps: one
    packed plant, a history column and a packed input row per sub-env."""

    def __init__(self, sc: Scenario, W: int, num_envs: int, model: Scenario):
        self.scenario, self.W, self.model = sc, W, model
        self.capacity = signal_capacity(sc, [])
        M = core.ring_size(core.history_length(sc))
        require_memory(
            8.0 * 5 * sc.states * (M + W + 1) * num_envs,
            f"the history of {M:.3g} grid points ({sc.h_max:g} s at dt = {sc.dt:g} s, "
            f"{num_envs} sub-env{'s' if num_envs != 1 else ''})",
            model.origin,
            history_cause(model),
        )
        self.num_envs = num_envs
        self.work = np.zeros(core.work_size(sc) + len(sc.terms) * sc.states + 2 * sc.states + 16)
        self.signals: dict[int, Any] = {}
        self._pack()

    def __setstate__(self, state: dict) -> None:
        # an unpickled env (another process): the generated code's addresses are this one's
        self.__dict__.update(state)
        core.refresh_nonlinear(self.pi, self.scenario)

    def _pack(self) -> None:
        sc = self.scenario
        self.pi, self.pf = core.pack_plant(
            sc, **self.capacity._asdict(), history=core.history_length(sc), past_points=self.W
        )
        rows = core.history_rows(self.pi)
        old = getattr(self, "hist", None)
        self.hist = (
            old
            if old is not None and old.shape[0] == rows
            else np.zeros((rows, self.num_envs, 5, sc.states))
        )
        self.sigs = pack_signals(
            [self.signals.get(i) or _NO_INPUT[sc.inputs] for i in range(self.num_envs)],
            self.capacity,
            sc.inputs,
        )

    def start(self, i: int, ep: RecordedEpisode) -> None:
        """Sub-env i starts `ep`: its recorded past, its input, its first sample."""
        wanted = signal_capacity(ep.scenario, [ep.signal])
        if any(
            w > c for w, c in zip(wanted, self.capacity, strict=True)
        ):  # a longer input than so far
            self.capacity = type(wanted)(
                *(max(w, c) for w, c in zip(wanted, self.capacity, strict=True))
            )
            self.signals[i] = ep.signal
            self._pack()
        else:
            self.signals[i] = ep.signal
            self.sigs[i] = pack_signals([ep.signal], self.capacity, ep.scenario.inputs)[0]
        if ep.past is not None:
            core.fill_past(self.hist, i, ep.past.values, ep.past.slopes, self.pi, self.pf)
        slope = ep.xdot_estimate
        core.history_push(self.hist, i, 0, ep.x[0], slope[0], slope[0], self.pi, self.pf)


def _empty_input(p: int):
    from .signals import sampled_input

    return sampled_input(0.0, 1.0, np.zeros((1, p)))


class _NoInputs(dict):
    """An input of zeros per channel count, for the rows of sub-envs not started yet."""

    def __missing__(self, p: int):
        self[p] = _empty_input(p)
        return self[p]


_NO_INPUT = _NoInputs()


class _Playback:
    """N sub-envs stepping through recorded episodes; sub-env i plays data file i mod F.

    The switching function of an action is evaluated on each sub-env's own history of its
    data (the core's ring, with the episode's recorded past), all sub-envs with the same
    recorded-past length in one compiled call per step.
    """

    def __init__(self, model: Scenario, recordings: list[Recording], num_envs: int):
        self.model = model
        self.recordings = recordings
        self.num_envs = N = num_envs
        self.segments = []
        self.unused = []
        for rec in recordings:
            segments, unused = find_segments(rec, model)
            if not segments:
                raise DataError(
                    rec.source,
                    "",
                    f"no stretch of complete samples covers the "
                    f"longest delay the model allows ({model.h_max:g} s) and a step "
                    "more; nothing can be estimated",
                )
            self.segments.append(segments)
            self.unused.append(unused)
        self._episodes: dict[tuple[int, int], RecordedEpisode] = {}
        first = self.episode(0, 0).scenario
        self.template = first
        self.files = np.arange(N) % len(recordings)
        self.current = np.zeros(N, dtype=np.int64)  # segment in play
        self.k = np.zeros(N, dtype=np.int64)
        self.playing: list[RecordedEpisode | None] = [None] * N
        self._stack: dict[str, np.ndarray] = {}  # the episodes in play, stacked (_restack)
        self._which = np.zeros(N, dtype=np.int64)  # each sub-env's row in the stack
        self.steps_in_play = np.zeros(N, dtype=np.int64)  # steps of each sub-env's episode
        self.U = model.action_size
        n, p, U = model.states, model.inputs, self.U
        self.layout = core.OutputLayout(n, p, U)
        self.histories: dict[int, _Histories] = {}  # by recorded-past length W
        self.low = action_space_for(model).low
        self.inv_range = 1.0 / (action_space_for(model).high - self.low)

    def episode(self, file: int, segment: int) -> RecordedEpisode:
        key = (file, segment)
        if key not in self._episodes:
            rec = self.recordings[file]
            self._episodes[key] = bind(self.model, rec, self.segments[file][segment])
            measured = {e.xdot is not None for e in self._episodes.values()}
            if len(measured) > 1:
                raise DataError(
                    rec.source,
                    "xdot0",
                    "some data files carry x' and others do "
                    "not; the observations of one environment must agree",
                )
        return self._episodes[key]

    def start(self, mask: np.ndarray, segments: np.ndarray) -> np.ndarray:
        """Start the episodes of `segments` (N,) in the sub-envs of mask; output rows (N, width)
        of their first observation (the others' rows are NaN)."""
        rows = np.full((self.num_envs, self.layout.width), np.nan)
        for i in np.flatnonzero(mask):
            f = int(self.files[i])
            self.current[i] = int(segments[i]) % len(self.segments[f])
            ep = self.episode(f, int(self.current[i]))
            W = ep.segment.past_points
            if W not in self.histories:
                self.histories[W] = _Histories(ep.scenario, W, self.num_envs, self.model)
            self.histories[W].start(int(i), ep)
            self.playing[i] = ep
            self.k[i] = 0
            self.steps_in_play[i] = ep.steps
        self._restack()
        self._observe(rows, np.flatnonzero(mask))
        return rows

    def _restack(self) -> None:
        """Stack the samples of the episodes in play (each once, however many sub-envs play
        it), padded to the longest, so a step gathers every sub-env's sample at once."""
        unique: dict[int, int] = {}
        eps: list[RecordedEpisode] = []
        for i, ep in enumerate(self.playing):
            if ep is None:
                continue
            if id(ep) not in unique:
                unique[id(ep)] = len(eps)
                eps.append(ep)
            self._which[i] = unique[id(ep)]
        length = max(ep.steps for ep in eps) + 1

        def stacked(get, width):
            out = np.full((len(eps), length, width), np.nan)
            for e, ep in enumerate(eps):
                values = get(ep)
                if values is not None:
                    out[e, : values.shape[0]] = values
            return out

        n, p, U = self.model.states, self.model.inputs, self.U
        dt = self.template.dt
        self._stack = {
            "x": stacked(lambda ep: ep.x, n),
            "xdot": stacked(lambda ep: ep.xdot, n),
            "u": stacked(lambda ep: ep.u, p),
            "udot": stacked(lambda ep: ep.udot, p),
            "slope": stacked(lambda ep: ep.xdot_estimate, n),
            "truth": stacked(lambda ep: ep.truth, U),
            "w": stacked(lambda ep: _forcing(ep.scenario, dt * np.arange(ep.steps + 1)), n),
            "scale": np.array([ep.residual_scale for ep in eps]),
            "has_truth": np.array([ep.truth is not None for ep in eps]),
        }

    def _observe(self, rows: np.ndarray, idx: np.ndarray) -> None:
        """Fill rows[idx] with each sub-env's sample at its step."""
        lay = self.layout
        e, ks = self._which[idx], self.k[idx]
        st = self._stack
        rows[idx, lay.t] = (ks * self.template.dt)[:, None]
        rows[idx, lay.x] = st["x"][e, ks]
        rows[idx, lay.xdot] = st["xdot"][e, ks]
        rows[idx, lay.u] = st["u"][e, ks]
        rows[idx, lay.udot] = st["udot"][e, ks]
        rows[idx, lay.w] = st["w"][e, ks]
        rows[idx, lay.truth] = st["truth"][e, ks]
        rows[idx, lay.reward] = 0.0
        rows[idx, lay.diverged] = 0.0

    def step(self, theta: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """Advance the sub-envs of mask by one sample holding the estimates theta (N, U)."""
        lay = self.layout
        rows = np.full((self.num_envs, lay.width), np.nan)
        stepping = np.flatnonzero(mask)
        self.k[stepping] += 1
        st = self._stack
        dt = self.template.dt
        for W, hist in self.histories.items():
            idx = (
                stepping
                if len(self.histories) == 1
                else np.array(
                    [i for i in stepping if self.playing[i].segment.past_points == W],
                    dtype=np.int64,
                )
            )
            if idx.size == 0:
                continue
            e, ks = self._which[idx], self.k[idx]
            actions = np.ascontiguousarray(theta[idx])
            delta = np.empty((idx.size, self.model.states))
            _step_histories(
                idx,
                ks,
                st["x"][e, ks],
                st["slope"][e, ks],
                actions,
                hist.hist,
                hist.sigs,
                hist.pi,
                hist.pf,
                delta,
                hist.work,
            )
            self._observe(rows, idx)
            rows[idx, lay.residual] = delta
            if st["has_truth"][e].all():
                err = actions - st["truth"][e, ks]
                rows[idx, lay.error] = err
                if self.U:
                    rows[idx, lay.reward] = -dt * np.mean(np.abs(err) * self.inv_range, axis=1)
            else:
                rows[idx, lay.reward] = -dt * np.mean(np.abs(delta) / st["scale"][e], axis=1)
        return rows

    def done(self, i: int) -> bool:
        return int(self.k[i]) >= int(self.steps_in_play[i])

    def model_of(self, i: int, guess: np.ndarray, obs: dict) -> dict:
        """What an estimator may know at reset (as `delay_env.env.make_model`), plus the
        recorded past, the data's time offset and the suggested differentiator window."""
        ep = self.playing[i]
        return model_for(
            ep.scenario,
            ep.signal,
            guess,
            obs,
            past=ep.past,
            derivative_window=ep.derivative_window,
            residual_filter=ep.residual_filter,
            t_offset=ep.t_offset,
            data=ep.recording.source,
            segment=ep.segment.index,
            segments=len(self.segments[int(self.files[i])]),
        )


class RecordedEnv(gym.Env):
    r"""On-line identification of a plant's delays and parameters from recorded samples.

    ## Description

    The same task as `DelayIdEnv`, on measured data: a model (a scenario file that describes
    the plant's structure, ``docs/data.md``) and a data file (CSV, Parquet, npz, or an episode
    log ``.mcap``/``.rrd``). Each step's observation is the file's sample at that step (after
    resampling onto a uniform grid); the action is the current estimate of the unknowns.

    ## Action Space

    ``Box(low, high, (U,), float64)`` of the unknowns in ``[unknown]`` order, as `DelayIdEnv`.
    A NaN, an estimate outside the bounds, or a wrong shape raises ``ValueError``.

    ## Observation Space

    As `DelayIdEnv`: ``t`` (1,) seconds since the episode's start, ``x`` (n,), ``xdot`` (n,)
    when the data carry x' (and the model does not say ``[measurement] xdot = false``), ``u``
    and ``udot`` (p,) when p > 0 (u' measured, or the input interpolant's slope), ``w`` (n,)
    with a forcing. ``info["model"]["t_offset"]`` is t = 0 on the data's time axis.

    ## Rewards

    With a truth (``truth_<name>`` columns, or values in the model's ``[params]``): minus the
    normalised absolute error times dt, as `DelayIdEnv`. Without one: minus dt times the mean
    of |Delta_j| / RMS(x'_j), the switching function (32) at the action.

    ## Starting State

    The stretch of data before the episode's start is its recorded past (its initial
    function): the longest delay the model allows, so every delayed value is data. A model
    that gives ``[initial]`` starts at the first sample instead. ``info["model"]`` is what an
    estimator may know, as in `DelayIdEnv`, plus ``past`` (the recorded past), ``t_offset``,
    ``derivative_window`` and ``residual_filter`` (what the data's noise suggests), ``data``,
    ``segment`` and ``segments``.

    ## Episode End

    Truncation at the last sample of the stretch (a gap ends it: the next ``reset`` steps the
    next stretch, cycling; ``options={"segment": k}`` picks one). Never terminated.

    ## Arguments

    | argument    | type                       | default  | meaning                              |
    |-------------|----------------------------|----------|--------------------------------------|
    | scenario    | str, Path, dict, Scenario  | required | the model                            |
    | data        | str, Path, Recording       | None     | the data file (None: the model's)    |
    | columns     | dict                       | None     | role -> the file's column name       |
    | render_mode | None                       | None     | no rendering                         |

    ## Vectorized environment

    ``gym.make_vec("delay_env/Recorded-v0", num_envs=N, scenario=..., data=[...])`` gives
    `RecordedVectorEnv`: sub-env i steps file i mod len(data) (one file with N seeds: N
    guesses on the same data).

    ## Version History

    * v0: initial version.
    """

    metadata = {"render_modes": []}

    def __init__(
        self,
        scenario=None,
        data=None,
        *,
        columns: Mapping[str, str] | None = None,
        render_mode: str | None = None,
    ):
        if render_mode is not None:
            raise ValueError("RecordedEnv does not render; render_mode must be None")
        self.render_mode = None
        model = resolve_scenario(scenario)
        self.model = model
        self._play = _Playback(model, load_data(model, data, columns), 1)
        self.scenario = self._play.template
        self.observation_space = observation_space_for(self.scenario)
        self.action_space = action_space_for(model)
        self.unknowns = model.unknown_names
        self._obs_keys = observation_keys(self.scenario, self._play.layout)
        self._action_shape = (model.action_size,)
        self._done = True
        self._next_segment = 0

    @property
    def recording(self) -> Recording:
        return self._play.recordings[0]

    @property
    def segments(self) -> list:
        """The stretches of data this env steps through (`delay_env.recorded.Segment`)."""
        return list(self._play.segments[0])

    def log_metadata(self) -> dict[str, Any]:
        """Metadata for episode logs (JSON-serialisable)."""
        return _log_metadata(self.model, self._play)

    def step(self, action):
        a = as_action(action, self._action_shape, self.unknowns)
        if self._done:
            raise RuntimeError("step() called on a finished episode: call reset() first")
        _check_action(self.model, a.reshape(1, -1), "", space=self.action_space)
        row = self._play.step(a.reshape(1, -1), np.ones(1, dtype=bool))[0]
        lay = self._play.layout
        obs = {key: row[sl] for key, sl in self._obs_keys}
        info = {"residual": row[lay.residual]}
        if self._play.episode(0, int(self._play.current[0])).has_truth:
            info["truth"] = row[lay.truth]
            info["error"] = row[lay.error]
        truncated = self._play.done(0)
        self._done = truncated
        return obs, float(row[lay.reward]), False, bool(truncated), info

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        opts = _parse_options(options, self.model, 1)
        segment = opts["segment"]
        if segment is None:
            segment = np.array([self._next_segment])
        rows = self._play.start(np.ones(1, dtype=bool), segment)
        count = len(self._play.segments[0])
        self._next_segment = (int(self._play.current[0]) + 1) % count
        guess = draw_guesses(self.model, self.np_random, opts.get("guess"))
        obs = {key: rows[0, sl] for key, sl in self._obs_keys}
        self._done = False
        return obs, {"model": self._play.model_of(0, guess, obs)}


class RecordedVectorEnv(VectorEnv):
    """N recorded episodes stepped together as one native `gymnasium.vector.VectorEnv`.

    Sub-env i steps data file i mod len(data): several files, or one file with several seeds
    (``reset(seed=s)`` seeds sub-env i with s + i, so each draws its own guesses). Same spaces
    (batched on axis 0), rewards and truncation as `RecordedEnv`; sub-envs on different files
    may end at different steps. Autoreset is ``AutoresetMode.NEXT_STEP``: the step after a
    sub-env's episode ends starts its next stretch of data (its action is ignored) with the
    new model in ``infos["model"]``.

    Parameters
    ----------
    num_envs : int
    scenario, data, columns : as `RecordedEnv` (data may be a list of files)
    render_mode : None
    """

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(
        self,
        num_envs: int = 1,
        scenario=None,
        data=None,
        *,
        columns: Mapping[str, str] | None = None,
        render_mode: str | None = None,
    ):
        if (
            not isinstance(num_envs, (int, np.integer))
            or isinstance(num_envs, bool)
            or num_envs < 1
        ):
            raise ValueError(f"num_envs must be a positive int, got {num_envs!r}")
        if render_mode is not None:
            raise ValueError("RecordedVectorEnv does not render; render_mode must be None")
        self.render_mode = None
        model = resolve_scenario(scenario)
        self.model = model
        self.num_envs = int(num_envs)
        self._play = _Playback(model, load_data(model, data, columns), self.num_envs)
        self.scenario = self._play.template
        self.single_observation_space = observation_space_for(self.scenario)
        self.single_action_space = action_space_for(model)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.unknowns = model.unknown_names
        self._obs_keys = observation_keys(self.scenario, self._play.layout)
        self._rngs = [seeding.np_random(None)[0] for _ in range(self.num_envs)]
        self._needs_reset = np.ones(self.num_envs, dtype=bool)
        self._started = False
        self._guess: dict = {}
        self._last_rows = np.full((self.num_envs, self._play.layout.width), np.nan)

    @property
    def recordings(self) -> list[Recording]:
        return list(self._play.recordings)

    def log_metadata(self) -> dict[str, Any]:
        meta = _log_metadata(self.model, self._play)
        meta["num_envs"] = self.num_envs
        return meta

    def _observation(self, rows: np.ndarray) -> dict[str, np.ndarray]:
        return {key: rows[:, sl] for key, sl in self._obs_keys}

    def _start(self, mask: np.ndarray, segments: np.ndarray, rows: np.ndarray, infos: dict):
        new = self._play.start(mask, segments)
        rows[mask] = new[mask]
        models = np.full(self.num_envs, None, dtype=object)
        for i in np.flatnonzero(mask):
            guess = draw_guesses(self.model, self._rngs[i], self._guess)
            obs = {key: rows[i, sl] for key, sl in self._obs_keys}
            models[i] = self._play.model_of(int(i), guess, obs)
        infos["model"] = models
        infos["_model"] = mask.copy()
        self._needs_reset[mask] = False

    def reset(self, *, seed=None, options: dict | None = None):
        opts = _parse_options(options, self.model, self.num_envs)
        mask = reset_mask(opts, self.num_envs)
        seed_generators(self._rngs, seed, mask)
        self._guess = opts.get("guess", {})
        segments = opts["segment"]
        if segments is None:
            segments = np.zeros(self.num_envs, dtype=np.int64)
        rows = self._last_rows.copy()
        infos: dict = {}
        self._start(mask, segments, rows, infos)
        self._last_rows = rows
        self._started = True
        return self._observation(rows), infos

    def step(self, actions):
        if not self._started:
            raise RuntimeError("step() called before reset(): call reset() first")
        actions = as_action(actions, (self.num_envs, self.model.action_size), self.unknowns)
        to_reset = self._needs_reset.copy()
        stepping = ~to_reset
        _check_action(
            self.model,
            actions[stepping],
            "sub-env ",
            np.flatnonzero(stepping),
            space=self.single_action_space,
        )
        play = self._play
        lay = play.layout
        rows = play.step(actions, stepping)
        infos: dict = {}
        if to_reset.any():
            nxt = (play.current + 1) % np.array([len(play.segments[f]) for f in play.files])
            self._start(to_reset, nxt, rows, infos)
        truncations = stepping & (play.k >= play.steps_in_play)
        rewards = np.where(stepping, rows[:, lay.reward], 0.0)
        infos["residual"] = rows[:, lay.residual]
        if all(e.has_truth for e in play._episodes.values()):
            infos["truth"] = rows[:, lay.truth]
            infos["error"] = rows[:, lay.error]
        self._needs_reset = truncations.copy()
        self._last_rows = rows
        terminations = np.zeros(self.num_envs, dtype=bool)
        return self._observation(rows), rewards, terminations, truncations, infos

    def close_extras(self, **kwargs):
        self._play = None


# -- shared helpers ------------------------------------------------------------------------
def _forcing(sc: Scenario, t: np.ndarray) -> np.ndarray | None:
    """W(t) of the known forcing (Remark 1) at times t (K,), shape (K, n); None without one."""
    if sc.forcing is None:
        return None
    return (
        np.asarray(sc.forcing.amplitude)[None, :]
        * np.sin(sc.forcing.omega * t + sc.forcing.phase)[:, None]
    )


def _parse_options(options, model: Scenario, num_envs: int) -> dict:
    """`parse_reset_options` plus ``segment``: the stretch of data to step (an int, or one
    per sub-env)."""
    rest = dict(options or {})
    segment = rest.pop("segment", None)
    opts = parse_reset_options(rest or None, model)
    opts.setdefault("reset_mask", None)
    if segment is not None:
        values = np.atleast_1d(np.asarray(segment))
        if (
            values.dtype.kind not in "iu"
            or values.ndim != 1
            or values.size not in (1, num_envs)
            or (values < 0).any()
        ):
            raise ValueError(
                f"options['segment'] must be an int >= 0 or a list of {num_envs}, got {segment!r}"
            )
        segment = np.broadcast_to(values, (num_envs,)).astype(np.int64)
    opts["segment"] = segment
    return opts


def _check_action(
    model: Scenario, actions: np.ndarray, label: str, index: Sequence[int] | None = None, space=None
) -> None:
    """Refuse a non-finite or out-of-bounds action (nothing is clipped); `space` the action
    space (made from the model when not given)."""
    if actions.size == 0:
        return
    space = space or action_space_for(model)
    bad = ~np.isfinite(actions) | (actions < space.low) | (actions > space.high)
    if bad.any():
        row, col = (int(v) for v in np.argwhere(bad)[0])
        name = model.unknown_names[col]
        value = float(actions[row, col])
        where = f"{label}{index[row] if index is not None else row}: " if label else ""
        if not np.isfinite(value):
            raise ValueError(
                f"{where}action[{col}] ({name}) is {value}: an estimate must be finite"
            )
        raise ValueError(
            f"{where}action[{col}] ({name}) = {value} is outside its bounds "
            f"[{space.low[col]}, {space.high[col]}]; the environment clips nothing"
        )


def _log_metadata(model: Scenario, play: _Playback) -> dict[str, Any]:
    return {
        "scenario": model.name,
        "scenario_origin": model.origin,
        "scenario_source": model.source,
        "description": model.description,
        "unknowns": list(model.unknown_names),
        "dt": play.template.dt,
        "duration": play.template.duration,
        "data": [rec.source for rec in play.recordings],
    }
