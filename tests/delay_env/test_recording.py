"""Resampling onto a uniform grid: exact data untouched, jitter and drift interpolated, gaps and
incomplete rows missing, piecewise-constant inputs held, noise estimated."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest

from delay_env.data_files import DataError, RawTable, read_table
from delay_env.recording import Recording, load_recording, resample

DT = 0.01


def write_csv(path: Path, columns: dict[str, np.ndarray]) -> Path:
    """float64 columns as CSV with every value's shortest exact spelling; NaN as an empty cell."""
    with open(path, "w", newline="") as stream:
        writer = csv.writer(stream)
        writer.writerow(list(columns))
        for values in zip(*columns.values(), strict=True):
            writer.writerow(["" if np.isnan(value) else repr(float(value)) for value in values])
    return path


def table(time: np.ndarray, **columns: np.ndarray) -> RawTable:
    """A RawTable made directly (time from 0), as read_table would give it."""
    time = np.asarray(time, np.float64)
    return RawTable(
        source="made.csv",
        time=time - time[0],
        columns={name: np.asarray(values, np.float64) for name, values in columns.items()},
        start=repr(float(time[0])),
        t0=float(time[0]),
        row_label="line",
        first_row=2,
        available=("t", *columns),
    )


def jittered_time(count: int, fraction: float, seed: int) -> np.ndarray:
    """k DT moved by up to ``fraction`` of a step, uniformly at random; the first stamp 0."""
    time = (
        np.arange(count) * DT + np.random.default_rng(seed).uniform(-fraction, fraction, count) * DT
    )
    time[0] = 0.0
    return time


# --- exact data --------------------------------------------------------------------------------


def test_on_grid_data_is_used_bit_for_bit(tmp_path):
    rng = np.random.default_rng(0)
    count = 500
    time = 3.5 + np.arange(count) * DT  # an offset clock: stamps as a logger would write them
    x = rng.normal(size=(count, 2))
    u = rng.normal(size=count)
    path = write_csv(tmp_path / "exact.csv", {"t": time, "x0": x[:, 0], "x1": x[:, 1], "u0": u})
    recording = load_recording(path, states=2, inputs=1)
    assert isinstance(recording, Recording)
    assert not recording.resampled and recording.jitter == 0.0
    assert recording.dt == DT and recording.samples == count and recording.rows == count
    np.testing.assert_array_equal(recording.x, x)
    np.testing.assert_array_equal(recording.u[:, 0], u)
    assert recording.missing_count == 0 and recording.xdot is None and recording.udot is None
    assert (recording.t0, recording.start) == (3.5, "3.5")
    np.testing.assert_array_equal(recording.t, np.arange(count) * DT)
    assert recording.duration == (count - 1) * DT
    assert (recording.states, recording.inputs) == (2, 1)


def test_derivatives_and_truth_on_the_grid():
    time = np.arange(6) * DT
    recording = resample(
        table(
            time,
            x0=np.sin(time),
            xdot0=np.cos(time),
            u0=time,
            udot0=np.ones(6),
            truth_h=np.full(6, 0.7),
        ),
        states=1,
        inputs=1,
        unknowns=["h", "k"],
    )
    np.testing.assert_array_equal(recording.xdot[:, 0], np.cos(time))
    np.testing.assert_array_equal(recording.udot[:, 0], np.ones(6))
    assert list(recording.truth) == ["h"]
    np.testing.assert_array_equal(recording.truth["h"], np.full(6, 0.7))


def test_no_inputs_and_a_partial_derivative_block():
    time = np.arange(5) * DT
    recording = resample(table(time, x0=time, x1=time, xdot0=time), states=2, inputs=0)
    assert recording.u.shape == (5, 0) and recording.hold.shape == (0,)
    assert recording.xdot is None  # xdot1 is not in the file
    assert recording.truth == {}


# --- off the grid ------------------------------------------------------------------------------


def test_jittered_stamps_of_a_smooth_signal_resample_accurately(tmp_path):
    time = jittered_time(2001, 0.03, seed=1)
    columns = {"t": time, "x0": np.sin(time), "x1": np.cos(3 * time), "u0": np.sin(2 * time)}
    path = write_csv(tmp_path / "jitter.csv", columns)
    recording = load_recording(path, states=2, inputs=1)
    assert recording.resampled
    assert recording.dt == np.median(np.diff(time))  # off the grid: the median itself
    assert abs(recording.dt - DT) < 0.01 * DT
    grid = recording.t
    assert recording.samples == math.floor(time[-1] / recording.dt + 1e-9) + 1
    assert np.max(np.abs(recording.x[:, 0] - np.sin(grid))) < 1e-6
    assert np.max(np.abs(recording.x[:, 1] - np.cos(3 * grid))) < 1e-6
    assert np.max(np.abs(recording.u[:, 0] - np.sin(2 * grid))) < 1e-6
    assert not recording.hold[0] and recording.missing_count == 0
    # uniform on +-3% of a step: each interval is a difference of two such, std 0.03 sqrt(2/3)
    assert recording.jitter == pytest.approx(0.03 * math.sqrt(2 / 3), rel=0.15)


def test_a_clock_running_fast_is_resampled_onto_the_given_step():
    time = np.arange(3000) * DT * 1.001
    recording = resample(table(time, x0=np.sin(time), u0=np.cos(time)), states=1, inputs=1, dt=DT)
    assert recording.resampled and recording.dt == DT
    assert recording.samples == math.floor(time[-1] / DT + 1e-9) + 1
    assert np.max(np.abs(recording.x[:, 0] - np.sin(recording.t))) < 1e-6
    assert recording.missing_count == 0


def test_a_drifting_rate_resamples_onto_the_median_step():
    steps = DT * (1 + 0.002 * np.sin(np.arange(2999) / 300))
    time = np.concatenate([[0.0], np.cumsum(steps)])
    recording = resample(table(time, x0=np.sin(time), u0=time), states=1, inputs=1)
    assert recording.resampled
    assert np.max(np.abs(recording.x[:, 0] - np.sin(recording.t))) < 1e-6
    assert recording.jitter > 0


def test_cubic_through_the_run_is_exact_for_a_cubic():
    time = jittered_time(200, 0.2, seed=4)
    recording = resample(table(time, x0=time**3 - time, u0=time), states=1, inputs=1)
    np.testing.assert_allclose(recording.x[:, 0], recording.t**3 - recording.t, rtol=0, atol=1e-13)


def test_a_run_of_two_samples_is_a_straight_line():
    time = np.array([0.0, 0.012, 0.05, 0.06, 0.07, 0.08])
    recording = resample(table(time, x0=time**2, u0=time), states=1, inputs=1, dt=DT, hold=False)
    assert recording.resampled
    np.testing.assert_array_equal(
        recording.missing, [False, False, True, True, True, False, False, False, False]
    )
    assert recording.x[1, 0] == pytest.approx(0.012**2 * (0.01 / 0.012), rel=1e-12)
    np.testing.assert_allclose(recording.x[5:, 0], time[2:] ** 2, rtol=1e-12)


def test_a_run_of_three_samples_is_a_parabola():
    time = np.array([0.0, 0.012, 0.021, 0.06, 0.07])
    recording = resample(
        table(time, x0=time**2 - time, u0=time), states=1, inputs=1, dt=DT, hold=False
    )
    np.testing.assert_array_equal(
        recording.missing, [False, False, False, True, True, True, False, False]
    )
    np.testing.assert_allclose(recording.x[1:3, 0], [0.01**2 - 0.01, 0.02**2 - 0.02], rtol=1e-12)


# --- gaps and incomplete rows ------------------------------------------------------------------


def test_a_gap_of_missing_rows_on_the_grid(tmp_path):
    time = np.arange(1000) * DT
    kept = np.ones(1000, bool)
    kept[500:520] = False
    path = write_csv(
        tmp_path / "gap.csv", {"t": time[kept], "x0": np.sin(time[kept]), "u0": np.cos(time[kept])}
    )
    recording = load_recording(path, states=1, inputs=1)
    assert not recording.resampled and recording.samples == 1000 and recording.rows == 980
    np.testing.assert_array_equal(recording.missing, ~kept)
    assert recording.missing_count == 20
    assert np.all(np.isnan(recording.x[~kept])) and np.all(np.isnan(recording.u[~kept]))
    np.testing.assert_array_equal(recording.x[kept, 0], np.sin(time[kept]))


def test_a_gap_in_jittered_data_is_missing_not_interpolated():
    time = jittered_time(1000, 0.03, seed=2)
    kept = np.ones(1000, bool)
    kept[300:330] = False
    time = time[kept]
    recording = resample(table(time, x0=np.sin(time), u0=np.cos(time)), states=1, inputs=1)
    tolerance = 1e-9 * recording.dt
    inside = (recording.t > time[299] + tolerance) & (recording.t < time[300] - tolerance)
    np.testing.assert_array_equal(recording.missing, inside)
    assert 29 <= recording.missing_count <= 31
    assert np.max(np.abs(recording.x[~inside, 0] - np.sin(recording.t[~inside]))) < 1e-6


def test_rows_with_empty_or_nan_cells_are_missing_grid_points(tmp_path):
    path = tmp_path / "holes.csv"
    lines = ["t,x0,x1,u0"] + [f"{k * DT!r},{k},{-k},{k % 3}" for k in range(10)]
    lines[4] = f"{3 * DT!r},3,,0"  # an empty cell
    lines[8] = f"{7 * DT!r},7,-7,nan"  # a NaN input
    path.write_text("\n".join(lines) + "\n")
    recording = load_recording(path, states=2, inputs=1)
    assert not recording.resampled and recording.rows == 10 and recording.samples == 10
    np.testing.assert_array_equal(np.flatnonzero(recording.missing), [3, 7])
    assert recording.missing_count == 2
    assert np.isnan(recording.x[3]).all() and np.isnan(recording.u[7]).all()  # the whole row goes
    assert recording.x[4, 0] == 4.0


def test_incomplete_rows_still_tell_the_rate():
    time = np.arange(11) * DT
    x = np.where(np.arange(11) % 2 == 0, time, np.nan)  # every other row without a state
    recording = resample(table(time, x0=x, u0=time), states=1, inputs=1)
    assert recording.dt == DT and recording.samples == 11 and recording.missing_count == 5


def test_truth_is_interpolated_linearly():
    time = jittered_time(300, 0.05, seed=3)
    truth = 0.5 + 0.1 * time
    recording = resample(
        table(time, x0=np.sin(time), u0=time, truth_h=truth), states=1, inputs=1, unknowns=["h"]
    )
    np.testing.assert_allclose(recording.truth["h"], 0.5 + 0.1 * recording.t, rtol=0, atol=1e-12)


# --- held inputs -------------------------------------------------------------------------------


def piecewise_constant(time: np.ndarray, seed: int) -> np.ndarray:
    levels = np.random.default_rng(seed).normal(size=len(time) // 50 + 1)
    return levels[np.arange(len(time)) // 50]


def test_a_piecewise_constant_input_is_detected_and_held():
    time = jittered_time(1000, 0.03, seed=5)
    steps = piecewise_constant(time, seed=6)
    recording = resample(
        table(time, x0=np.sin(time), u0=steps, u1=np.sin(time)), states=1, inputs=2
    )
    np.testing.assert_array_equal(recording.hold, [True, False])
    latest = np.searchsorted(time, recording.t + 1e-9 * recording.dt, side="right") - 1
    np.testing.assert_array_equal(recording.u[:, 0], steps[latest])
    assert np.max(np.abs(recording.u[:, 1] - np.sin(recording.t))) < 1e-6


def test_hold_can_be_forced_either_way():
    time = jittered_time(400, 0.03, seed=7)
    steps = piecewise_constant(time, seed=8)
    held = resample(table(time, x0=time, u0=np.sin(time)), states=1, inputs=1, hold=True)
    latest = np.searchsorted(time, held.t + 1e-9 * held.dt, side="right") - 1
    np.testing.assert_array_equal(held.u[:, 0], np.sin(time)[latest])
    interpolated = resample(table(time, x0=time, u0=steps), states=1, inputs=1, hold=False)
    assert not interpolated.hold[0]
    assert not np.array_equal(interpolated.u[:, 0], steps[latest])


def test_a_constant_input_is_not_held():
    time = jittered_time(100, 0.03, seed=9)
    recording = resample(table(time, x0=time, u0=np.ones(100)), states=1, inputs=1)
    assert not recording.hold[0]


# --- noise -------------------------------------------------------------------------------------


@pytest.mark.parametrize("sigma", [1e-3, 1e-2])
def test_the_noise_estimate_is_close_to_the_true_standard_deviation(sigma):
    time = np.arange(5000) * DT
    noise = np.random.default_rng(10).normal(scale=sigma, size=(5000, 2))
    x = np.column_stack([np.sin(time), 3 * np.cos(0.5 * time)]) + noise
    recording = resample(table(time, x0=x[:, 0], x1=x[:, 1], u0=time), states=2, inputs=1)
    np.testing.assert_allclose(recording.noise, sigma, rtol=0.2)


def test_the_noise_estimate_is_zero_without_four_consecutive_points():
    time = np.arange(7) * DT
    x = np.array([0.0, 1.0, 5.0, np.nan, 2.0, 3.0, 1.0])
    recording = resample(table(time, x0=x, u0=time), states=1, inputs=1)
    np.testing.assert_array_equal(recording.noise, [0.0])


# --- refused -----------------------------------------------------------------------------------


def test_too_few_complete_samples():
    time = np.arange(5) * DT
    with pytest.raises(DataError) as caught:
        resample(table(time, x0=[1.0, np.nan, np.nan, np.nan, np.nan], u0=time), states=1, inputs=1)
    expected = (
        "made.csv: too few complete samples (1 complete grid points of 5; at least 2 are needed)"
    )
    assert str(caught.value) == expected
    with pytest.raises(DataError, match="too few complete samples"):
        resample(table([0.0], x0=[1.0], u0=[1.0]), states=1, inputs=1)


@pytest.mark.parametrize(
    ("options", "where"),
    [
        ({"gap": 1.0}, "gap"),
        ({"gap": 0.5}, "gap"),
        ({"gap": float("nan")}, "gap"),
        ({"dt": 0.0}, "dt"),
        ({"dt": -0.01}, "dt"),
        ({"dt": float("inf")}, "dt"),
        ({"dt": float("nan")}, "dt"),
        ({"hold": "sometimes"}, "hold"),
        ({"hold": 1}, "hold"),
    ],
)
def test_bad_options_are_data_errors(tmp_path, options, where):
    time = np.arange(5) * DT
    with pytest.raises(DataError) as caught:
        resample(table(time, x0=time, u0=time), states=1, inputs=1, **options)
    assert caught.value.where == where and str(caught.value).startswith(f"made.csv: {where}: ")
    path = write_csv(tmp_path / "run.csv", {"t": time, "x0": time, "u0": time})
    with pytest.raises(DataError) as caught:
        load_recording(path, states=1, inputs=1, **options)
    assert caught.value.where == where


def test_a_needed_column_missing_from_the_table():
    time = np.arange(5) * DT
    with pytest.raises(DataError) as caught:
        resample(table(time, x0=time), states=1, inputs=1)
    assert (
        str(caught.value)
        == "made.csv: column u0: missing (the model needs it; columns in the file: t, x0)"
    )


def test_load_recording_passes_the_column_mapping(tmp_path):
    time = np.arange(20) * DT
    path = write_csv(
        tmp_path / "named.csv", {"TimeStamp": time, "temperature": np.sin(time), "heater": time}
    )
    recording = load_recording(
        path, states=1, inputs=1, columns={"t": "TimeStamp", "x0": "temperature", "u0": "heater"}
    )
    np.testing.assert_array_equal(recording.x[:, 0], np.sin(time))
    assert read_table(
        path, needed=["x0"], columns={"x0": "temperature", "t": "TimeStamp"}
    ).columns.keys() == {"x0"}
