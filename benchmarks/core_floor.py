"""How far the generic batch step is from a kernel written by hand for one scenario.

`DelayIdVectorEnv`'s core reads the scenario's structure (terms, entries, delays, inputs,
kernels) from packed arrays at every step, computes what the sub-envs at one grid point share
once, then loops over them (`delay_env.core`, "Batch step"). This script writes Example 1's
step by hand (scalar state, the two-sided logic left out because the window it times holds no
discontinuity), runs both from the same state for the same steps, checks that they agree, and
prints ns per sub-env step of each: the hand kernel is the floor a scenario-specialised core
could reach. A last row times the generic core on the nonlinear Mackey-Glass scenario, whose
right-hand side is generated code the core calls through its address (no hand kernel: the
ratio is to Example 1's generic step).

    python benchmarks/core_floor.py [--num-envs 1024] [--steps 200] [--repeats 7]
"""

from __future__ import annotations

import argparse
import math
import time

import numba as nb
import numpy as np

from delay_env import core
from delay_env.vector_env import DelayIdVectorEnv

H_X, H_XDL, H_XDR, H_P0, H_P1 = core.H_X, core.H_XDL, core.H_XDR, core.H_P0, core.H_P1


@nb.njit(inline="always")
def _hermite(hist, i, k, s, inv_dt, dt, mask):
    u = s * inv_dt
    j = min(max(int(math.floor(u)), 0), k - 1)  # noqa: RUF046 (numba: keep the int)
    tau = u - j
    a, b = j & mask, (j + 1) & mask
    t2 = tau * tau
    t3 = t2 * tau
    return (
        (2 * t3 - 3 * t2 + 1) * hist[a, i, H_X, 0]
        + (t3 - 2 * t2 + tau) * dt * hist[a, i, H_XDR, 0]
        + (-2 * t3 + 3 * t2) * hist[b, i, H_X, 0]
        + (t3 - t2) * dt * hist[b, i, H_XDL, 0]
    )


@nb.njit(nogil=True)
def example1_step(theta, hist, kstep, a0, a1, h, dt, low, high):
    """Example 1, x' = a0 x(t) + a1 x(t - h), one RK4 step per sub-env: x, x', the residual at
    the held estimate theta, the error and the reward, as the generic core computes them."""
    N = kstep.shape[0]
    mask = hist.shape[0] - 1
    out = np.empty((N, 5))
    inv_dt = 1.0 / dt
    for i in range(N):
        k = kstep[i]
        t = k * dt
        b = k & mask
        x, k1 = hist[b, i, H_X, 0], hist[b, i, H_XDR, 0]
        delayed_mid = _hermite(hist, i, k, t + 0.5 * dt - h, inv_dt, dt, mask)
        delayed_end = _hermite(hist, i, k, t + dt - h, inv_dt, dt, mask)
        k2 = a0 * (x + 0.5 * dt * k1) + a1 * delayed_mid
        k3 = a0 * (x + 0.5 * dt * k2) + a1 * delayed_mid
        k4 = a0 * (x + dt * k3) + a1 * delayed_end
        x1 = x + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        d1 = a0 * x1 + a1 * delayed_end
        nb_ = (k + 1) & mask
        ma, mb = k1 * dt, d1 * dt
        i0 = dt * (0.5 * x + ma / 12.0 + 0.5 * x1 - mb / 12.0)
        i1 = t * i0 + dt * dt * (0.15 * x + ma / 30.0 + 0.35 * x1 - mb / 20.0)
        hist[nb_, i, H_P0, 0] = hist[b, i, H_P0, 0] + i0
        hist[nb_, i, H_P1, 0] = hist[b, i, H_P1, 0] + i1
        hist[nb_, i, H_X, 0] = x1
        hist[nb_, i, H_XDL, 0] = d1
        hist[nb_, i, H_XDR, 0] = d1
        kstep[i] = k + 1
        estimate = theta[i, 0]
        residual = d1 - (
            a0 * x1 + a1 * _hermite(hist, i, k + 1, t + dt - estimate, inv_dt, dt, mask)
        )
        error = abs(estimate - h)
        out[i, 0] = x1
        out[i, 1] = d1
        out[i, 2] = residual
        out[i, 3] = error
        out[i, 4] = -dt * error / (high - low)
    return out


def generic_step(plant, estimates):
    """One call of the vector env's core on all sub-envs of `plant`, as `Plant.step` makes it."""
    mask = np.ones(plant.kstep.shape[0], dtype=bool)

    def step():
        return plant._step(
            mask,
            estimates,
            plant.hist,
            plant.kstep,
            plant.sigs,
            plant.pi,
            plant.pf,
            plant.noise,
            0,
            plant.work,
            *plant._shared,
        )

    return step


def best_ns(step, hist, kstep, steps: int, repeats: int) -> float:
    """Thread-CPU ns per sub-env step of `step`: best of `repeats` runs of `steps` calls, each
    from the state `hist`, `kstep` held when called (restored before every run)."""
    start_hist, start_k = hist.copy(), kstep.copy()
    best = math.inf
    for _ in range(repeats):
        hist[...] = start_hist
        kstep[...] = start_k
        begin = time.thread_time()
        for _ in range(steps):
            step()
        best = min(best, time.thread_time() - begin)
    return best / steps / kstep.shape[0] * 1e9


def mackey_glass_ns(num_envs: int, steps: int, repeats: int) -> float:
    """ns per sub-env step of the generic core on the Mackey-Glass scenario (from t = 3)."""
    venv = DelayIdVectorEnv(num_envs=num_envs, scenario="mackey_glass")
    _, info = venv.reset(seed=0)
    estimates = np.array([m["guess"] for m in info["model"]])
    for _ in range(3000):
        venv.step(estimates)
    plant = venv._plant
    return best_ns(generic_step(plant, estimates), plant.hist, plant.kstep, steps, repeats)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--num-envs", type=int, default=1024)
    parser.add_argument("--steps", type=int, default=200, help="steps per timed repeat")
    parser.add_argument("--repeats", type=int, default=7, help="best of this many")
    args = parser.parse_args(argv)
    N = args.num_envs
    venv = DelayIdVectorEnv(num_envs=N, scenario="example1")
    _, info = venv.reset(seed=0)
    estimates = np.array([m["guess"] for m in info["model"]])
    plant, lay = venv._plant, venv._plant.layout
    for _ in range(3000):  # t = 3: the lookups at t - 1 and t - 0.8 see no discontinuity
        venv.step(estimates)
    sc = venv.scenario
    params = {p.name: p.value for p in sc.params}
    a0, a1, h = params["a0"], params["a1"], params["h"]
    low, high = sc.unknowns[0].low, sc.unknowns[0].high
    start_hist, start_k = plant.hist.copy(), plant.kstep.copy()
    generic = generic_step(plant, estimates)
    hand_hist, hand_k = start_hist.copy(), start_k.copy()

    def hand():
        return example1_step(estimates, hand_hist, hand_k, a0, a1, h, sc.dt, low, high)

    # agreement over the timed window, from the same state
    worst = 0.0
    for _ in range(args.steps):
        rows, ours = generic(), hand()
        theirs = np.stack(
            [
                rows[:, lay.x][:, 0],
                rows[:, lay.xdot][:, 0],
                rows[:, lay.residual][:, 0],
                rows[:, lay.error][:, 0],
                rows[:, lay.reward],
            ],
            axis=1,
        )
        worst = max(worst, float(np.max(np.abs(theirs - ours) / (1.0 + np.abs(ours)))))

    # both timed from the state the agreement check started from
    plant.hist[...], plant.kstep[...] = start_hist, start_k
    hand_hist[...], hand_k[...] = start_hist, start_k
    generic_ns = best_ns(generic, plant.hist, plant.kstep, args.steps, args.repeats)
    hand_ns = best_ns(hand, hand_hist, hand_k, args.steps, args.repeats)
    nonlinear_ns = mackey_glass_ns(N, args.steps, args.repeats)
    print(
        f"## Batch step: generic core vs a kernel written for Example 1 (N = {N}, thread CPU time, "
        f"best of {args.repeats} x {args.steps} steps)\n"
    )
    print("| kernel | ns / sub-env step | ratio to the hand kernel |")
    print("|---|---:|---:|")
    print(f"| generic core (`step_envs`) | {generic_ns:.0f} | {generic_ns / hand_ns:.1f}x |")
    print(f"| hand-written Example 1 | {hand_ns:.0f} | 1.0x |")
    print(
        f"| generic core, Mackey-Glass (generated rhs) | {nonlinear_ns:.0f} | - "
        f"({nonlinear_ns / generic_ns:.1f}x Example 1's generic step) |"
    )
    print(
        "\nLargest relative difference of x, x', residual, error, reward over the window: "
        f"{worst:.1e}"
    )


if __name__ == "__main__":
    main()
