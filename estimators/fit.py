"""Fit a model to recorded data: an on-line estimator run over a file's samples.

    >>> result = estimators.fit("run1.csv", "plant.toml")          # doctest: +SKIP
    >>> result.estimate, result.stderr, result.t_converged          # doctest: +SKIP

`fit_batch` steps a `delay_env.RecordedVectorEnv` through every stretch of complete samples of
the data (one episode each; `delay_env.recorded`) with one estimator object, which starts each
stretch from the estimate the previous one ended with: over a gap the estimate is held. One
sub-env per seed: the seeds draw the guesses the model leaves open.

The result (`FitResult`), on the data's time axis (seconds from the first sample):

- ``estimates``: the on-line estimate after each sample (NaN before the first stretch's
  recorded past is complete, held over gaps); ``final`` its last value;
- ``t_converged``: the first time after which every unknown stays within
  tol_c = max(0.01 |ref_c|, 0.001 (max_c - min_c), 3 jitter_c) of ref, the median of the last
  10 % of the on-line estimates, to the end (None: it never settles); jitter_c is the standard
  deviation of the last half (on noisy data the estimate jitters, and settling is judged
  against that jitter);
- ``estimate``: the mean of the on-line estimate over the settled part [t_converged, end] (the
  last 10 % when it never settles): on noisy data it averages the estimator's jitter out;
- ``stderr``: its standard errors (`estimators.uncertainty`) over the same samples;
- ``identifiability``: the `delay-id check` analysis of the data at the estimate.

Default estimator (`default_estimator`): Algorithm C (the integral form, which needs no x')
when the data carry no x' or an input is piecewise constant (held), Algorithm A otherwise.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from delay_env import RecordedVectorEnv
from delay_env.env import resolve_scenario
from delay_env.recorded import RecordedEpisode, episode_trajectory
from delay_env.recorded_env import load_data
from delay_env.recording import Recording
from delay_env.scenario_types import Scenario

from . import metrics
from .base import Estimator, make
from .uncertainty import standard_errors

__all__ = ["FitResult", "default_estimator", "fit", "fit_batch"]

#: the share of the on-line estimates, at the end, whose median is the settled reference
SETTLED_TAIL = 0.1
#: the share of the on-line estimates, at the end, whose spread is their jitter
JITTER_TAIL = 0.5


def default_estimator(model: Scenario, recording: Recording) -> str:
    """``"algorithm_c"`` when the data carry no x' (or the model ignores it) or an input is
    held between samples (piecewise constant: u' = 0 between its jumps, which the integral
    form sees), ``"algorithm_a"`` otherwise; Algorithm A too when C cannot take the model
    (kernels, time-varying coefficients)."""
    no_xdot = recording.xdot is None or not model.measurement.xdot
    if no_xdot or bool(np.any(recording.hold)):
        if not model.kernels and not any(
            p.is_time_varying for p in model.params if p.name not in model.delay_params()
        ):
            return "algorithm_c"
    return "algorithm_a"


@dataclass(eq=False)
class FitResult:
    """One fit of a model to recorded data (module docstring).

    Attributes
    ----------
    data, model, estimator : str
        The data file, the model (its name) and the estimator's name.
    params : dict
        The estimator's parameters.
    seed : int
    unknowns : tuple of str
    low, high : ndarray, shape (U,)
    times : ndarray, shape (J,)
        The data's grid, seconds from the first sample.
    estimates : ndarray, shape (J, U)
    final, estimate, stderr : ndarray, shape (U,)
    t_converged : float or None
    settled_from : float
        Where the part averaged into `estimate` starts.
    truth : ndarray, shape (U,), or None
        The true values at the end, when the data or the model give them.
    samples, rows, missing, unused, segments : int
        Grid points, the file's rows, grid points without a complete sample, complete samples
        no episode uses (too short a stretch), stretches of data (episodes).
    residual_std : ndarray, shape (n,)
        RMS of the switching function (32) at the estimate over the settled part.
    identifiability : IdentifiabilityReport or None
    files : list of str
        Logs and the plot written.
    """

    data: str
    model: str
    estimator: str
    params: dict[str, Any]
    seed: int
    unknowns: tuple[str, ...]
    low: np.ndarray
    high: np.ndarray
    times: np.ndarray
    estimates: np.ndarray
    final: np.ndarray
    estimate: np.ndarray
    stderr: np.ndarray
    t_converged: float | None
    settled_from: float
    truth: np.ndarray | None
    samples: int
    rows: int
    missing: int
    unused: int
    segments: int
    residual_std: np.ndarray
    dt: float
    resampled: bool
    jitter: float
    identifiability: Any = None
    gaps: list[tuple[float, float]] = field(default_factory=list)
    files: list[str] = field(default_factory=list)
    #: one line per log or plot file that could not be written; the fit itself is complete
    log_errors: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        """The ``delay-id fit --json`` object (JSON-serialisable; null for NaN or inf)."""

        def numbers(values):
            return [_number(v) for v in np.asarray(values, dtype=np.float64)]

        truth = None if self.truth is None else numbers(self.truth)
        abs_error = None if self.truth is None else numbers(np.abs(self.estimate - self.truth))
        out = {
            "data": self.data,
            "model": self.model,
            "scenario": self.model,
            "estimator": self.estimator,
            "params": dict(self.params),
            "seed": self.seed,
            "unknowns": list(self.unknowns),
            "estimate": numbers(self.estimate),
            "stderr": numbers(self.stderr),
            "final": numbers(self.final),
            "t_converged": _number(self.t_converged),
            "settled_from": _number(self.settled_from),
            "truth": truth,
            "abs_error": abs_error,
            "samples": self.samples,
            "rows": self.rows,
            "missing": self.missing,
            "unused": self.unused,
            "segments": self.segments,
            "dt": self.dt,
            "resampled": self.resampled,
            "jitter": _number(self.jitter),
            "residual_std": numbers(self.residual_std),
            "identifiable": None
            if self.identifiability is None
            else bool(self.identifiability.identifiable),
            "files": list(self.files),
            "log_errors": list(self.log_errors),
        }
        return out

    def format(self) -> str:
        """The human summary of ``delay-id fit``."""
        lines = [f"data {self.data}  model {self.model}  estimator {self.estimator}"]
        grid = f"{self.samples} samples on a {self.dt:g} s grid"
        if self.resampled:
            grid += (
                f" (resampled from {self.rows} rows; jitter {100 * self.jitter:.1f}% of the step)"
            )
        lines.append(
            grid + f", {self.missing} missing, {self.segments} stretch"
            f"{'es' if self.segments != 1 else ''} of data"
            + (f", {self.unused} samples unused" if self.unused else "")
        )
        head = f"{'unknown':>10} {'estimate':>14} {'stderr':>10}"
        if self.truth is not None:
            head += f" {'truth':>12} {'|error|':>10}"
        lines.append(head)
        for c, name in enumerate(self.unknowns):
            line = f"{name:>10} {self.estimate[c]:14.8g} {self.stderr[c]:10.2e}"
            if self.truth is not None:
                line += f" {self.truth[c]:12.6g} {abs(self.estimate[c] - self.truth[c]):10.2e}"
            lines.append(line)
        if self.t_converged is not None:
            lines.append(
                f"settled (within 1% of its final value) at t = {self.t_converged:.3f} s;"
                f" estimate: the mean over [{self.settled_from:.3f} s, end]"
            )
        else:
            lines.append(
                "did not settle within 1% of its final value; estimate: the mean of "
                "the last 10% of the on-line estimates"
            )
        if self.identifiability is not None:
            rep = self.identifiability
            verdict = "identifiable" if rep.identifiable else "NOT identifiable"
            reasons = "" if rep.identifiable else ": " + "; ".join(rep.reasons)
            lines.append(f"the data at the estimate: {verdict}{reasons} (delay-id check)")
        return "\n".join(lines)

    def plot(self, path) -> Path:
        """A PNG of the on-line estimate against time, one panel per unknown, with the fitted
        estimate and its +-3 standard errors, the settling time and the gaps."""
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        U = len(self.unknowns)
        fig, axes = plt.subplots(U, 1, figsize=(8, 2.4 * U + 0.6), sharex=True, squeeze=False)
        for c, ax in enumerate(axes[:, 0]):
            ax.plot(self.times, self.estimates[:, c], lw=1.2, label="on-line estimate")
            est, se = self.estimate[c], self.stderr[c]
            ax.axhline(est, color="k", lw=0.8, ls="--", label="fitted estimate")
            if math.isfinite(se) and se > 0:
                ax.axhspan(
                    est - 3 * se,
                    est + 3 * se,
                    color="k",
                    alpha=0.12,
                    lw=0,
                    label="+-3 standard errors",
                )
            if self.truth is not None:
                ax.axhline(self.truth[c], color="tab:green", lw=1.0, label="truth")
            if self.t_converged is not None:
                ax.axvline(self.t_converged, color="tab:red", lw=0.8, ls=":", label="settled")
            for a, b in self.gaps:
                ax.axvspan(a, b, color="tab:orange", alpha=0.15, lw=0)
            ax.set_ylabel(self.unknowns[c])
            ax.grid(alpha=0.3)
        axes[0, 0].legend(loc="best", fontsize=8)
        axes[0, 0].set_title(f"{self.model} on {Path(self.data).name} ({self.estimator})")
        axes[-1, 0].set_xlabel("time since the first sample (s)")
        fig.tight_layout()
        path = Path(path)
        fig.savefig(path, dpi=110)
        plt.close(fig)
        return path


def _number(value) -> float | None:
    if value is None:
        return None
    value = float(value)
    return value if math.isfinite(value) else None


def _settle(times, estimates, low, high):
    """(t_converged or None, the index the settled part starts at) of estimates (J, U) over
    the estimated samples (NaN rows are not estimated): within max(the run's tolerance, 3
    times the jitter) of the tail's median (module docstring)."""
    ok = np.flatnonzero(np.all(np.isfinite(estimates), axis=1))
    tail = ok[int(math.floor((1.0 - SETTLED_TAIL) * ok.size)) :]
    ref = np.median(estimates[tail], axis=0)
    jitter = np.std(estimates[ok[int(math.floor((1.0 - JITTER_TAIL) * ok.size)) :]], axis=0)
    tol = np.maximum(metrics.tolerance(ref, low, high), 3.0 * jitter)
    inside = np.all(np.abs(estimates[ok] - ref) <= tol, axis=1)
    outside = np.flatnonzero(~inside)
    first = 0 if outside.size == 0 else outside[-1] + 1
    if first >= ok.size:
        return None, int(tail[0])
    return float(times[ok[first]]), int(ok[first])


def _grid_parts(episodes: list[RecordedEpisode], start: int):
    """(episode, its steps on the grid from index `start` on) for each episode."""
    parts = []
    for ep in episodes:
        seg = ep.segment
        first = max(seg.start, start)
        if first <= seg.stop - 1:
            parts.append((ep, np.arange(first - seg.start, seg.stop - seg.start)))
    return parts


def fit_batch(
    data,
    model,
    estimator: Estimator | str | None = None,
    *,
    seeds: Sequence[int] | int = (0,),
    guess: Mapping[str, float] | None = None,
    params: Mapping[str, Any] | None = None,
    columns: Mapping[str, str] | None = None,
    log_dir=None,
    log_formats: Sequence[str] = ("rrd", "mcap"),
    plot: bool = False,
    analyse: bool = True,
    progress: bool = False,
    pairwise: bool = False,
) -> list[FitResult]:
    """Fit `model` to each data file once per seed, all at once where the data allow (one
    vector env and one estimator for the stretches of data of one length).

    Parameters
    ----------
    data : str, path, Recording, or a sequence of them
        The data files (CSV, Parquet, npz, .mcap, .rrd; ``docs/data.md``); None: the model's
        ``[data] file``.
    model : Scenario, str, path or dict
        A model file or a built-in scenario's name.
    estimator : Estimator, str or None
        None: `default_estimator` (of the first file).
    seeds : int or sequence of int
        An int n means seeds 0..n-1; each draws the guesses the model leaves open.
    guess : dict, optional
        Initial guesses overriding the model's.
    params : dict, optional
        The estimator's parameters (when given by name).
    columns : dict, optional
        Role -> the file's column name (``{"t": "TimeStamp", "x0": "temperature"}``).
    log_dir : path, optional
        Write each episode's ``.rrd`` and ``.mcap`` there (and, with `plot`, the PNG).
    plot : bool
        Write a PNG of the estimate against time into `log_dir` (or the working directory).
    analyse : bool
        Run the identifiability analysis of the data at the estimate.
    progress : bool
        Show a progress bar (on a terminal).
    pairwise : bool
        Fit file i with seeds[i] only (as many seeds as files), not with every seed.

    Returns
    -------
    list of FitResult
        One per file and seed, files first (file 0 with each seed, then file 1, ...).
    """
    sc = resolve_scenario(model)
    recordings = load_data(sc, data, columns)
    if estimator is None:
        estimator = default_estimator(sc, recordings[0])
    est = make(estimator, **dict(params or {})) if isinstance(estimator, str) else estimator
    seeds = list(range(seeds)) if isinstance(seeds, (int, np.integer)) else [int(s) for s in seeds]
    if pairwise:
        if len(seeds) != len(recordings):
            raise ValueError(f"pairwise: {len(seeds)} seeds for {len(recordings)} data files")
        items = list(enumerate(seeds))
    else:
        items = [(f, seed) for f in range(len(recordings)) for seed in seeds]
    batch = _BatchFit(sc, est, recordings, items, seeds, guess, log_dir, log_formats, progress)
    batch.run()
    results = batch.results(analyse)
    if plot:
        _write_plots(results, sc, est, Path(log_dir) if log_dir is not None else Path.cwd())
    return results


@dataclass(eq=False)
class _ItemRecord:
    """What `fit_batch` keeps of one (file, seed) while it steps through the stretches."""

    #: (J, U) the on-line estimate after each sample, NaN where none was made yet
    estimates: np.ndarray
    #: the estimate the last stretch ended with, held over the gap to the next one
    held: np.ndarray | None = None
    #: the grid index where the held estimate's gap starts
    held_until: int = 0
    episodes: list[RecordedEpisode] = field(default_factory=list)
    files: list[str] = field(default_factory=list)
    log_errors: list[str] = field(default_factory=list)


class _BatchFit:
    """The stepping of `fit_batch`: round s runs the s-th stretch of every item (file, seed),
    the items whose stretches have one length together (one vector env, one estimator)."""

    def __init__(self, sc, est, recordings, items, seeds, guess, log_dir, log_formats, progress):
        self.sc = sc
        self.est = est
        self.recordings = recordings
        self.items = items  # (file index, seed) of each fit
        self.seeds = seeds
        self.guess = guess
        self.log_dir = log_dir
        self.log_formats = log_formats
        self.progress = progress
        # one playback per file, for its stretches of data
        self.plays = [RecordedVectorEnv(1, sc, [rec])._play for rec in recordings]
        U = sc.action_size
        self.records = [_ItemRecord(np.full((recordings[f].samples, U), np.nan)) for f, _ in items]
        self.bar = None

    def run(self) -> None:
        """Step every round's groups through their stretches."""
        rounds = max(len(play.segments[0]) for play in self.plays)
        for s in range(rounds):
            for steps, members in self._groups(s).items():
                self._run_group(s, steps, members)
        if self.bar is not None:
            self.bar.close()

    def _segments(self, n: int):
        return self.plays[self.items[n][0]].segments[0]

    def _groups(self, s: int) -> dict[int, list[int]]:
        """The items of round s by the length of their stretch: each group steps together."""
        groups: dict[int, list[int]] = {}
        for n in range(len(self.items)):
            if s < len(self._segments(n)):
                groups.setdefault(self._segments(n)[s].steps, []).append(n)
        return groups

    def _run_group(self, s: int, steps: int, members: list[int]) -> None:
        """Step one group's s-th stretches, `steps` samples each, recording the estimates."""
        venv = RecordedVectorEnv(
            len(members), self.sc, [self.recordings[self.items[n][0]] for n in members]
        )
        play = venv._play  # (closing the env lets it go)
        env, logger = venv, None
        if self.log_dir is not None:
            from logging_tools import VectorEpisodeLogger

            logger = env = VectorEpisodeLogger(
                venv,
                self.log_dir,
                formats=tuple(self.log_formats),
                estimator=self.est.name,
                estimator_params=self.est.get_params(),
            )
        try:
            action = self._reset(env, s, members)
            segs = [self._segments(n)[s] for n in members]
            for a, n in enumerate(members):
                record = self.records[n]
                if record.held is not None:
                    record.estimates[record.held_until : segs[a].start] = record.held
                record.estimates[segs[a].start] = action[a]
            for k in range(1, steps + 1):
                obs, _, _, _, infos = env.step(action)
                action = self.est(obs)
                for a, n in enumerate(members):
                    self.records[n].estimates[segs[a].start + k] = action[a]
                if self.bar is not None:
                    self.bar.update(len(members))
        finally:
            if logger is not None:
                logger.close()
        self._end_stretch(s, play, logger, members, segs, action)

    def _reset(self, env, s: int, members: list[int]) -> np.ndarray:
        """Reset env to the stretches of round s and the estimator to their models: the first
        round draws its guesses from the items' seeds, later ones start from the held
        estimate."""
        options: dict[str, Any] = {"segment": s}
        if self.guess:
            options["guess"] = dict(self.guess)
        first = [self.items[n][1] for n in members] if s == 0 else None
        obs, infos = env.reset(seed=first, options=options)
        models = list(infos["model"])
        if s > 0:  # over a gap the estimate is held
            models = [
                dict(m, guess=self.records[n].held.copy())
                for m, n in zip(models, members, strict=True)
            ]
        action = self.est.reset(models, seed=self.seeds[0])
        if self.progress and self.bar is None:  # once the estimator took the model
            from tqdm.auto import tqdm

            total = sum(seg.steps for n in range(len(self.items)) for seg in self._segments(n))
            self.bar = tqdm(
                total=total,
                desc=f"fit {self.sc.name} / {self.est.name}",
                unit="sample",
                leave=False,
                disable=None,
            )
        return action

    def _end_stretch(self, s, play, logger, members, segs, action) -> None:
        """Hold each member's last estimate and keep its episode and log files."""
        alone = len(members) == 1
        for a, n in enumerate(members):
            record = self.records[n]
            record.held = action[a].copy()
            record.held_until = segs[a].stop
            record.episodes.append(play.episode(a, s))
            if logger is not None:
                record.files += [str(p) for p in logger.files if _logged_for(p, a, alone)]
                record.log_errors += [
                    fail.message for fail in logger.failures if _logged_for(fail.path, a, alone)
                ]

    def results(self, analyse: bool) -> list[FitResult]:
        """One `FitResult` per item, in the items' order."""
        play0 = self.plays[0]
        low, high = play0.low, play0.low + 1.0 / play0.inv_range
        results = []
        for n, (f, seed) in enumerate(self.items):
            record = self.records[n]
            results.append(
                _result(
                    self.sc,
                    self.est,
                    self.recordings[f],
                    self.plays[f],
                    seed,
                    low,
                    high,
                    record.estimates,
                    record.episodes,
                    record.files,
                    analyse,
                )
            )
            results[-1].log_errors = record.log_errors
        return results


def _logged_for(path, sub_env: int, alone: bool) -> bool:
    """Whether a log file of a group's logger belongs to its sub-env `sub_env` (the only one
    when `alone`)."""
    return f"env{sub_env}__" in Path(path).name or alone


def _write_plots(results: list[FitResult], sc, est, folder: Path) -> None:
    """Each result's plot into `folder`; a file that cannot be written is a log error."""
    for result in results:
        stem = f"{_slug(sc.name)}__{est.name}__{_slug(Path(result.data).stem)}__seed{result.seed}"
        path = folder / f"{stem}.png"
        try:
            result.files.append(str(result.plot(path)))
        except OSError as exc:  # a full disk must not lose the fit
            result.log_errors.append(f"cannot write {path}: {exc.strerror or exc}")


def _result(sc, est, rec, play, seed, low, high, series, episodes, files, analyse) -> FitResult:
    """The `FitResult` of one file and seed from its on-line estimates (J, U)."""
    segments = play.segments[0]
    times = rec.dt * np.arange(rec.samples)
    t_conv, first = _settle(times, series, low, high)
    settled = series[first:]
    estimate = settled[np.all(np.isfinite(settled), axis=1)].mean(axis=0)
    try:
        se = standard_errors(
            _grid_parts(episodes, first),
            estimate,
            span=_differentiator_samples(est, episodes[0]) - 1,
        )
        stderr, residual_std = se.stderr, se.residual_std
    except ValueError:
        stderr, residual_std = np.full(sc.action_size, np.nan), np.full(sc.states, np.nan)
    truth = episodes[-1].truth[-1] if episodes[-1].truth is not None else None
    gaps = [
        (float(times[a.stop - 1]), float(times[b.window]))
        for a, b in zip(segments[:-1], segments[1:], strict=True)
    ]
    return FitResult(
        data=rec.source,
        model=sc.name,
        estimator=est.name,
        params=est.get_params(),
        seed=seed,
        unknowns=sc.unknown_names,
        low=low,
        high=high,
        times=times,
        estimates=series,
        final=series[segments[-1].stop - 1].copy(),
        estimate=estimate,
        stderr=stderr,
        t_converged=t_conv,
        settled_from=float(times[first]),
        truth=None if truth is None else np.asarray(truth, dtype=np.float64),
        samples=rec.samples,
        rows=rec.rows,
        missing=rec.missing_count,
        unused=sum(play.unused),
        segments=len(segments),
        residual_std=residual_std,
        dt=rec.dt,
        resampled=rec.resampled,
        jitter=rec.jitter,
        identifiability=_analyse(episodes, estimate, seed) if analyse else None,
        gaps=gaps,
        files=list(files),
    )


def _slug(text: str) -> str:
    import re

    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("_")[:60] or "data"


def _differentiator_samples(est: Estimator, ep: RecordedEpisode) -> int:
    """The differentiator's window in samples (the residuals' correlation length)."""
    window = getattr(est, "savgol_window", None) or ep.derivative_window
    if window is None:  # noise-free data: the fourth-order difference over 5 samples
        return 5
    return max(1, int(round(window / ep.scenario.dt)) + 1)


def _analyse(episodes: list[RecordedEpisode], estimate: np.ndarray, seed: int):
    """The identifiability analysis of the longest stretch of data at the estimate."""
    from delay_env.identifiability import analyse_trajectory

    ep = max(episodes, key=lambda e: e.steps)
    try:
        return analyse_trajectory(episode_trajectory(ep, estimate), seed=seed)
    except (ValueError, np.linalg.LinAlgError):
        return None


def fit(
    data,
    model,
    estimator: Estimator | str | None = None,
    *,
    seed: int = 0,
    guess: Mapping[str, float] | None = None,
    params: Mapping[str, Any] | None = None,
    columns: Mapping[str, str] | None = None,
    log_dir=None,
    log_formats: Sequence[str] = ("rrd", "mcap"),
    plot: bool = False,
    analyse: bool = True,
    progress: bool = False,
) -> FitResult:
    """Fit `model` to `data` with one estimator run (see `fit_batch` for the arguments).

    Raises
    ------
    delay_env.DataError
        For a bad data file (one line naming the file, the row or column).
    delay_env.ScenarioError
        For a bad model file.
    NotApplicable
        When the estimator cannot take the model.
    """
    return fit_batch(
        data,
        model,
        estimator,
        seeds=[seed],
        guess=guess,
        params=params,
        columns=columns,
        log_dir=log_dir,
        log_formats=log_formats,
        plot=plot,
        analyse=analyse,
        progress=progress,
    )[0]
