"""`Plant`: a batch of N copies of one scenario's plant, stepping the compiled core together.

The single environment is a `Plant` with N = 1, the vector environment one with N = num_envs:
the dynamics exist once, in `delay_env.core`. `simulate` runs a whole episode and returns a
`Trajectory` that can evaluate x, x' and the residual Delta anywhere along it (identifiability
analysis and tests use it).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import core
from .resources import history_cause, require_memory
from .scenario_types import Scenario
from .signals import InputSignal, input_capacity, realise_input

__all__ = ["HistoryLookup", "Plant", "Trajectory", "simulate", "input_capacity", "METHODS"]

#: integration methods: name -> core code
METHODS = {"rk4": 0, "euler": 1}

#: observation-noise rows drawn at a time per sub-env
NOISE_BLOCK = 1024


def _require_plant_memory(sc: Scenario, N: int, history: int | None) -> None:
    """Refuse a batch whose history (and per-sub-env rows) would not fit the memory budget."""
    M = core.ring_size(history or core.history_length(sc))
    n = sc.states
    block = NOISE_BLOCK if sc.measurement.noise_std > 0 else 1
    sines, jumps = input_capacity(sc)
    per_env = 5 * M * n + 2 * block * n + core.signal_width(sc.inputs, sines, jumps)
    if history is None:
        what = (
            f"the history of {M:.3g} grid points ({sc.h_max:g} s at dt = {sc.dt:g} s, "
            f"{N} sub-env{'s' if N != 1 else ''} of {n} state{'s' if n != 1 else ''})"
        )
        where = history_cause(sc)
    else:
        what = f"a stored trajectory of {M:.3g} grid points ({sc.duration:g} s at dt = {sc.dt:g} s)"
        where = "duration and dt"
    require_memory(8.0 * N * per_env, what, sc.origin, where)


def refuse_model(scenario: Scenario) -> None:
    """Raise `ScenarioError` when `scenario` cannot be simulated: a model of the plant's
    structure (no dt, duration or true value of an unknown) can only be fitted to data."""
    missing = scenario.missing_for_simulation
    if missing:
        from .scenario import ScenarioError

        raise ScenarioError(
            scenario.origin,
            missing[0],
            f"a model without {', '.join(missing)} cannot be simulated; fit it to data "
            "(delay-id fit DATA --model MODEL, or the delay_env/Recorded-v0 environment)",
        )


class Plant:
    """N sub-envs of one scenario, stepped by one compiled call.

    Parameters
    ----------
    scenario : Scenario
    num_envs : int
        N, the batch size.
    method : {"rk4", "euler"}
        Classical RK4 on the dense history (default), or explicit Euler (the paper's choice).
    divergence_bound : float
        A sub-env whose |x| exceeds this (or is not finite) is reported diverged.
    history : int, optional
        Ring length in grid points (default: enough for h_max).
    parallel : bool
        Spread the sub-envs over numba's threads (``numba.set_num_threads``). Off by default:
        it pays on an otherwise idle machine with large batches, and costs several times the
        serial step when the cores are busy (other processes, or parallel comparison workers).
    """

    def __init__(
        self,
        scenario: Scenario,
        num_envs: int = 1,
        *,
        method: str = "rk4",
        divergence_bound: float = core.DIVERGENCE_BOUND,
        history: int | None = None,
        parallel: bool = False,
    ):
        refuse_model(scenario)
        if method not in METHODS:
            raise ValueError(f"method must be one of {sorted(METHODS)}, got {method!r}")
        if not (divergence_bound > 0):
            raise ValueError(f"divergence_bound must be > 0, got {divergence_bound!r}")
        self.scenario = scenario
        self.num_envs = N = int(num_envs)
        self.method = method
        self._method_code = METHODS[method]
        n, p, U = scenario.states, scenario.inputs, scenario.action_size
        _require_plant_memory(scenario, N, history)
        self.sines, self.jumps = input_capacity(scenario)
        self.pi, self.pf = core.pack_plant(
            scenario,
            sines=self.sines,
            jumps=self.jumps,
            divergence_bound=divergence_bound,
            history=history,
        )
        self.history_length = int(self.pi[self.pi[core.IS_DIMS] + core.D_M])
        self.hist = np.zeros((self.history_length, N, 5, n))
        self.kstep = np.zeros(N, dtype=np.int64)
        self.signal_width = core.signal_width(p, self.sines, self.jumps)
        self.sigs = np.zeros((N, max(self.signal_width, 1)))
        self.signals: list[InputSignal | None] = [None] * N
        self.noise_std = scenario.measurement.noise_std
        block = NOISE_BLOCK if self.noise_std > 0 else 1
        self.noise = np.zeros((N, block, 2 * n))
        self.work = np.zeros((N, core.work_row_size(scenario)))
        self.layout = core.OutputLayout(n, p, U)
        self.n_steps = scenario.n_steps
        self._all = np.ones(N, dtype=bool)
        self._step = core.step_envs_parallel if parallel else core.step_envs
        floats, ints = core.shared_sizes(self.pi)
        self._shared = np.empty(floats), np.zeros(ints + N, dtype=np.int64)  # + the groups of N

    # -- episode control -----------------------------------------------------------------

    def __getstate__(self) -> dict:
        # the compiled stepper by name: a pickled numba dispatcher would recompile, uncached
        state = dict(self.__dict__)
        state["_step"] = state["_step"] is core.step_envs_parallel
        return state

    def __setstate__(self, state: dict) -> None:
        # an unpickled plant (another process): the generated code's addresses are this one's
        self.__dict__.update(state)
        self._step = core.step_envs_parallel if state["_step"] else core.step_envs
        core.refresh_nonlinear(self.pi, self.scenario)

    def reset(self, rngs, mask: np.ndarray | None = None) -> np.ndarray:
        """Start new episodes in the sub-envs of `mask` (all by default), drawing each one's
        input and noise from ``rngs[i]`` (a numpy Generator). Returns the output rows (N, width)."""
        mask = self._all if mask is None else np.asarray(mask, dtype=bool)
        sc = self.scenario
        for i in np.flatnonzero(mask):
            signal = realise_input(
                sc.input, sc.inputs, rngs[i], t_start=-sc.h_max, t_end=sc.duration, dt=sc.dt
            )
            self.signals[i] = signal
            if self.signal_width:
                self.sigs[i, : self.signal_width] = signal.pack(self.sines, self.jumps)
            if self.noise_std > 0:
                self.noise[i] = rngs[i].standard_normal(self.noise.shape[1:])
        return core.reset_envs(
            mask, self.hist, self.kstep, self.sigs, self.pi, self.pf, self.noise, self.work
        )

    def step_arguments(self, theta: np.ndarray, mask: np.ndarray | None = None) -> tuple:
        """The arguments of the core's step (`delay_env.core.step_envs`) for the estimates theta
        (N, U) and the sub-envs of `mask` (N,) bool (all by default): what its compiled
        signature is made of."""
        mask = self._all if mask is None else mask
        return (
            mask,
            theta,
            self.hist,
            self.kstep,
            self.sigs,
            self.pi,
            self.pf,
            self.noise,
            self._method_code,
            self.work,
            *self._shared,
        )

    def step(self, theta: np.ndarray, rngs=None, mask: np.ndarray | None = None) -> np.ndarray:
        """Advance the sub-envs of `mask` by dt holding the estimates theta (N, U).

        The core validates theta (finite, within bounds) before changing anything; the output's
        code column says which sub-env and column failed."""
        mask = self._all if mask is None else mask
        saved = None
        if self.noise_std > 0:
            block = self.noise.shape[1]
            due = np.flatnonzero(((self.kstep + 1) % block == 0) & mask)
            if due.size:
                # a rejected action must leave everything as it was, generators included
                saved = [(i, rngs[i].bit_generator.state, self.noise[i].copy()) for i in due]
                for i in due:
                    self.noise[i] = rngs[i].standard_normal(self.noise.shape[1:])
        out = self._step(*self.step_arguments(theta, mask))
        if saved is not None and (out[:, self.layout.code] > 0.0).any():
            for i, state, block_values in saved:
                rngs[i].bit_generator.state = state
                self.noise[i] = block_values
        return out

    # -- state ---------------------------------------------------------------------------
    def state(self, i: int = 0) -> np.ndarray:
        """The true (noise-free) x of sub-env i now, shape (n,)."""
        k = self.kstep[i]
        return self.hist[k % self.history_length, i, core.H_X].copy()

    def time(self, i: int = 0) -> float:
        return float(self.kstep[i] * self.scenario.dt)


@dataclass(frozen=True, eq=False)
class HistoryLookup:
    """A whole stored trajectory of sub-env 0 in the core's layout: what `Trajectory` reads
    x(s), x'(s), f and d f / d theta from.

    Attributes
    ----------
    hist : ndarray, shape (rows, 1, 5, n)
        The history (`core.history_rows`), holding every grid point 0 ... last.
    sig : ndarray, shape (width,)
        The packed input row.
    pi, pf : ndarray
        The packed plant (`core.pack_plant`).
    last : int
        The last grid point stored.
    work : ndarray
        Scratch of the core's right-hand side.
    signal : InputSignal
        The input the row packs.
    """

    hist: np.ndarray
    sig: np.ndarray
    pi: np.ndarray
    pf: np.ndarray
    last: int
    work: np.ndarray
    signal: InputSignal


@dataclass(eq=False)
class Trajectory:
    """An episode on the dt grid: simulated (true, noise-free values) or recorded data.

    Attributes
    ----------
    t : ndarray, shape (S+1,)
    x, xdot : ndarray, shape (S+1, n)
        xdot is the right derivative x'(t+) (recorded data: observed, or the centred fit).
    u, udot : ndarray, shape (S+1, p)
    w : ndarray, shape (S+1, n)
        The forcing W(t).
    truth : ndarray, shape (S+1, U)
        The true unknowns (recorded data: the values the trajectory is analysed at).
    lookup : HistoryLookup
    """

    scenario: Scenario
    t: np.ndarray
    x: np.ndarray
    xdot: np.ndarray
    u: np.ndarray
    udot: np.ndarray
    w: np.ndarray
    truth: np.ndarray
    lookup: HistoryLookup

    def __setstate__(self, state: dict) -> None:
        # unpickled in another process: the generated code's addresses are only valid where taken
        self.__dict__.update(state)
        core.refresh_nonlinear(self.lookup.pi, self.scenario)

    @property
    def signal(self) -> InputSignal:
        return self.lookup.signal

    def at(self, s) -> tuple[np.ndarray, np.ndarray]:
        """x(s) and x'(s) at any times s <= t_end (initial function for s < 0); shapes (len, n)."""
        ss = np.atleast_1d(np.asarray(s, dtype=np.float64))
        n = self.scenario.states
        xs, dxs = np.empty((ss.size, n)), np.empty((ss.size, n))
        lk = self.lookup
        for a, v in enumerate(ss):
            core.history_value(lk.hist, 0, lk.last, v, v + 1.0, lk.pi, lk.pf, xs[a], dxs[a])
        return xs, dxs

    def rhs(self, theta=None, steps=None) -> tuple[np.ndarray, np.ndarray]:
        """f(t_k, theta) and d f / d theta at grid steps k (all by default).

        Returns arrays of shape (len(steps), n) and (len(steps), n, U); theta (U,) defaults to
        the truth at t = 0."""
        sc = self.scenario
        U = sc.action_size
        theta = self.truth[0] if theta is None else np.asarray(theta, dtype=np.float64)
        if theta.shape != (U,):
            raise ValueError(f"theta must have shape ({U},), got {theta.shape}")
        ks = (
            np.arange(self.t.size, dtype=np.int64) if steps is None else np.asarray(steps, np.int64)
        )
        f = np.zeros((ks.size, sc.states))
        jac = np.zeros((ks.size, sc.states, U))
        lk = self.lookup
        core.eval_at_times(ks, lk.hist, lk.sig, lk.pi, lk.pf, theta, lk.last, f, jac, lk.work)
        return f, jac

    def residual(self, theta=None, steps=None) -> np.ndarray:
        """Delta(t_k, theta) = x'(t_k) - f(t_k, theta) (32), shape (len(steps), n)."""
        ks = np.arange(self.t.size) if steps is None else np.asarray(steps, np.int64)
        f, _ = self.rhs(theta, ks)
        return self.xdot[ks] - f


def simulate(
    scenario: Scenario,
    *,
    seed: int | None = 0,
    method: str = "rk4",
    duration: float | None = None,
) -> Trajectory:
    """Simulate one episode of `scenario` (true values, no noise) and keep all of it.

    Parameters
    ----------
    seed : int, optional
        Seeds the random input exactly as ``env.reset(seed=seed)`` would.
    method : {"rk4", "euler"}
    duration : float, optional
        Defaults to the scenario's.
    """
    import dataclasses

    from gymnasium.utils import seeding

    if duration is not None:
        scenario = dataclasses.replace(scenario, duration=float(duration))
    steps = scenario.n_steps
    plant = Plant(scenario, 1, method=method, history=steps + core.history_length(scenario) + 4)
    rng, _ = seeding.np_random(seed)
    draw_guesses(scenario, rng)  # same draw order as the environment
    lay = plant.layout
    rows = np.empty((steps + 1, lay.width))
    rows[0] = plant.reset([rng])[0]
    theta = np.asarray([[(u.low + u.high) / 2 for u in scenario.unknowns for _ in range(u.size)]])
    theta = theta.reshape(1, scenario.action_size)
    for k in range(steps):
        rows[k + 1] = plant.step(theta, [rng])[0]
    M = plant.history_length
    idx = np.arange(steps + 1) % M
    x = plant.hist[idx, 0, core.H_X].copy()
    xdot = plant.hist[idx, 0, core.H_XDR].copy()
    lookup = HistoryLookup(
        plant.hist,
        plant.sigs[0],
        plant.pi,
        plant.pf,
        int(plant.kstep[0]),
        plant.work[0],
        plant.signals[0],
    )
    return Trajectory(
        scenario,
        rows[:, lay.t][:, 0].copy(),
        x,
        xdot,
        rows[:, lay.u].copy(),
        rows[:, lay.udot].copy(),
        rows[:, lay.w].copy(),
        rows[:, lay.truth].copy(),
        lookup,
    )


def draw_guesses(scenario: Scenario, rng: np.random.Generator, override=None) -> np.ndarray:
    """Initial guesses in action order: given ones, `override` (name -> value), or uniform in
    [min, max] from `rng` (drawn first, before the input, so the order is fixed)."""
    override = dict(override or {})
    out = []
    for u in scenario.unknowns:
        names = u.action_names
        for name in names:
            value = u.guess if u.guess is not None else float(rng.uniform(u.low, u.high))
            if name in override:
                value = override[name]
            elif u.name in override:
                value = override[u.name]
            out.append(float(value))
    return np.asarray(out, dtype=np.float64)
