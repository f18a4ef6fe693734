"""Reading data files: every format gives the same samples; every bad file one DataError line.

The reference samples come from a tiny deterministic Gymnasium env (no simulation core): its
episode is logged to ``.mcap`` and ``.rrd`` by ``logging_tools.EpisodeLogger`` and the same
values are written to CSV, Parquet and npz; all five must read back bit for bit.
"""

from __future__ import annotations

import csv
import json
import os
import pickle
import shutil
import subprocess
import sys
import threading
from pathlib import Path

import gymnasium as gym
import numpy as np
import pandas as pd
import pytest

from delay_env import data_files, data_messages
from delay_env.data_files import DataError, RawTable, read_table
from delay_env.recording import load_recording

DT = 0.01
STEPS = 40
UNKNOWNS = ("h", "k")
ROLES = ("x0", "x1", "xdot0", "xdot1", "u0", "udot0", "truth_h", "truth_k")
NEEDED = ["x0", "x1", "u0"]
OPTIONAL = ["xdot0", "xdot1", "udot0", "truth_h", "truth_k"]


class TinyPlant(gym.Env):
    """x = (sin t, cos t) + a seeded offset, u = sin 3t; every array float64; truth drifts."""

    metadata = {"render_modes": []}

    def __init__(self, episode_steps: int = STEPS) -> None:
        self.episode_steps = episode_steps
        self.unknowns = list(UNKNOWNS)
        box = lambda size: gym.spaces.Box(-np.inf, np.inf, (size,), np.float64)  # noqa: E731
        self.observation_space = gym.spaces.Dict(
            {"t": box(1), "x": box(2), "xdot": box(2), "u": box(1), "udot": box(1)}
        )
        self.action_space = gym.spaces.Box(0.0, 5.0, (2,), np.float64)

    def log_metadata(self) -> dict:
        return {"scenario": "tiny", "unknowns": self.unknowns, "dt": DT}

    def _observation(self) -> dict:
        t = self._k * DT
        return {
            "t": np.array([t]),
            "x": np.array([np.sin(t), np.cos(t)]) + self._offset,
            "xdot": np.array([np.cos(t), -np.sin(t)]),
            "u": np.array([np.sin(3 * t)]),
            "udot": np.array([3 * np.cos(3 * t)]),
        }

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._k = 0
        self._offset = self.np_random.normal(size=2)
        return self._observation(), {}

    def step(self, action):
        self._k += 1
        info = {"truth": np.array([0.7 + 0.001 * self._k, 1.3])}
        return self._observation(), 0.0, False, self._k >= self.episode_steps, info


def run_episode(env: gym.Env, seed: int = 3) -> dict[str, np.ndarray]:
    """Run one episode; the rows it produced (reset first, truth NaN there), role -> (K,)."""
    observations, truths = [env.reset(seed=seed)[0]], [np.full(2, np.nan)]
    while True:
        observation, _, terminated, truncated, info = env.step(np.array([1.0, 1.0]))
        observations.append(observation)
        truths.append(info["truth"])
        if terminated or truncated:
            break
    rows = {"t": np.array([o["t"][0] for o in observations])}
    for key in ("x", "xdot", "u", "udot"):
        stacked = np.stack([o[key] for o in observations])
        rows.update({f"{key}{k}": stacked[:, k] for k in range(stacked.shape[1])})
    truth = np.stack(truths)
    rows.update({f"truth_{name}": truth[:, k] for k, name in enumerate(UNKNOWNS)})
    return rows


def write_csv(path: Path, rows: dict[str, np.ndarray], delimiter: str = ",") -> Path:
    with open(path, "w", newline="") as stream:
        writer = csv.writer(stream, delimiter=delimiter)
        writer.writerow(list(rows))
        for values in zip(*rows.values(), strict=True):
            writer.writerow(["" if np.isnan(value) else repr(float(value)) for value in values])
    return path


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> tuple[dict[str, np.ndarray], dict[str, Path]]:
    """The env's rows, and the same rows as .mcap, .rrd, .csv, .tsv, .parquet and .npz files."""
    from logging_tools import EpisodeLogger

    directory = tmp_path_factory.mktemp("formats")
    env = EpisodeLogger(TinyPlant(), directory / "logs")
    rows = run_episode(env)
    env.close()
    files = {path.suffix[1:]: path for path in env.files}
    files["csv"] = write_csv(directory / "run.csv", rows)
    files["tsv"] = write_csv(directory / "run.tsv", rows, delimiter="\t")
    pd.DataFrame(rows).to_parquet(directory / "run.parquet")
    files["parquet"] = directory / "run.parquet"
    arrays = {"t": rows["t"], "x": np.column_stack([rows["x0"], rows["x1"]])}
    arrays["xdot"] = np.column_stack([rows["xdot0"], rows["xdot1"]])
    arrays.update({name: rows[name] for name in ("u0", "udot0", "truth_h", "truth_k")})
    np.savez(directory / "run.npz", **arrays)
    files["npz"] = directory / "run.npz"
    return rows, files


FORMATS = ["csv", "tsv", "parquet", "npz", "mcap", "rrd"]


@pytest.mark.parametrize("file_format", FORMATS)
def test_every_format_reads_the_same_samples_bit_for_bit(reference, file_format):
    rows, files = reference
    table = read_table(files[file_format], needed=NEEDED, optional=OPTIONAL)
    assert isinstance(table, RawTable)
    assert table.time.dtype == np.float64 and table.time[0] == 0.0
    np.testing.assert_array_equal(table.time, rows["t"])
    assert set(table.columns) == set(ROLES)
    for role in ROLES:
        assert table.columns[role].dtype == np.float64, role
        np.testing.assert_array_equal(table.columns[role], rows[role], err_msg=role)
    assert table.source == str(files[file_format])
    assert (table.start, table.t0) == ("0.0", 0.0)
    expected_label = ("line", 2) if file_format in ("csv", "tsv") else ("row", 1)
    assert (table.row_label, table.first_row) == expected_label


@pytest.mark.parametrize("file_format", ["mcap", "rrd"])
def test_an_episode_log_keeps_its_metadata(reference, file_format):
    table = read_table(reference[1][file_format], needed=NEEDED)
    assert table.meta["unknowns"] == list(UNKNOWNS)
    assert table.meta["initial_observation"]["x"] == list(reference[0]["x0"][:1]) + list(
        reference[0]["x1"][:1]
    )
    assert set(table.columns) == set(NEEDED)  # optional columns only when asked for


def test_every_format_gives_the_same_recording(reference):
    rows, files = reference
    recordings = [
        load_recording(files[name], states=2, inputs=1, unknowns=UNKNOWNS) for name in FORMATS
    ]
    first = recordings[0]
    assert (
        not first.resampled
        and first.dt == DT
        and first.samples == STEPS + 1
        and first.missing_count == 0
    )
    np.testing.assert_array_equal(first.x, np.column_stack([rows["x0"], rows["x1"]]))
    for recording in recordings[1:]:
        for name in ("x", "xdot", "u", "udot", "missing", "hold", "noise"):
            np.testing.assert_array_equal(
                getattr(recording, name), getattr(first, name), err_msg=name
            )
        for name in UNKNOWNS:
            np.testing.assert_array_equal(recording.truth[name], first.truth[name])
        assert recording.dt == first.dt and recording.rows == first.rows


def test_reading_a_csv_does_not_import_logging_tools():
    code = (
        "import sys, delay_env.data_files, delay_env.recording; "
        "print('logging_tools' in sys.modules)"
    )
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True
    )
    assert result.stdout.strip() == "False"


# --- columns -----------------------------------------------------------------------------------


def test_a_column_mapping_names_the_files_columns_and_extra_columns_are_ignored(tmp_path):
    path = tmp_path / "plant.csv"
    path.write_text(
        "TimeStamp,operator,temperature,heater,notes\n"
        "0.0,anna,20.5,1.0,start\n"
        '0.5,bob,20.75,1.0,"door, open"\n'
        "1.0,,21.0,0.0,xyz\n"
    )
    table = read_table(
        path, needed=["x0", "u0"], columns={"t": "TimeStamp", "x0": "temperature", "u0": "heater"}
    )
    np.testing.assert_array_equal(table.time, [0.0, 0.5, 1.0])
    np.testing.assert_array_equal(table.columns["x0"], [20.5, 20.75, 21.0])
    np.testing.assert_array_equal(table.columns["u0"], [1.0, 1.0, 0.0])
    assert set(table.columns) == {"x0", "u0"}
    assert table.available == ("TimeStamp", "operator", "temperature", "heater", "notes")


def test_a_mapped_cell_error_names_both_the_files_column_and_the_role(tmp_path):
    path = tmp_path / "plant.csv"
    path.write_text("time,temperature\n0,1\n1,warm\n")
    with pytest.raises(DataError) as caught:
        read_table(path, needed=["x0"], columns={"t": "time", "x0": "temperature"})
    assert str(caught.value) == f"{path}: line 3, column temperature (x0): 'warm' is not a number"


def test_a_mapping_to_a_column_the_file_lacks_names_it(tmp_path):
    path = tmp_path / "plant.csv"
    path.write_text("t,temperature\n0,1\n")
    with pytest.raises(DataError) as caught:
        read_table(path, needed=["x0"], columns={"x0": "temp"})
    assert caught.value.where == "columns"
    assert str(caught.value) == (
        f"{path}: columns: x0 = 'temp' names no column of the file (columns in the file: t, "
        f"temperature)"
    )


@pytest.mark.parametrize("role", ["y0", "x", "x01", "truth_", "truth_1a", "T"])
def test_a_mapping_key_that_is_not_a_role_is_refused(tmp_path, role):
    path = write_csv(tmp_path / "run.csv", {"t": np.arange(3.0), "x0": np.ones(3)})
    with pytest.raises(DataError) as caught:
        read_table(path, needed=["x0"], columns={role: "x0"})
    assert caught.value.where == "columns" and repr(role) in caught.value.reason


def test_optional_columns_are_read_only_when_present(tmp_path):
    path = write_csv(
        tmp_path / "run.csv", {"t": np.arange(3.0), "x0": np.ones(3), "truth_h": np.full(3, 0.5)}
    )
    table = read_table(path, needed=["x0"], optional=["xdot0", "truth_h", "truth_k"])
    assert set(table.columns) == {"x0", "truth_h"}


def test_empty_cells_markers_and_infinities_are_missing(tmp_path):
    path = tmp_path / "cells.csv"
    path.write_text("t,x0,u0\n0,,1\n1,NaN,nan\n2,NA,inf\n3,-inf,4.5\n4, 2.5 ,N/A\n")
    table = read_table(path, needed=["x0", "u0"])
    np.testing.assert_array_equal(table.columns["x0"], [np.nan, np.nan, np.nan, np.nan, 2.5])
    np.testing.assert_array_equal(table.columns["u0"], [1.0, np.nan, np.nan, 4.5, np.nan])


def test_semicolons_with_decimal_commas_and_whitespace_separated_columns(tmp_path):
    semicolons = tmp_path / "de.csv"
    semicolons.write_text("t;x0;u0\n0,0;1,5;2\n0,5;-2,25;3\n")
    table = read_table(semicolons, needed=["x0", "u0"])
    np.testing.assert_array_equal(table.time, [0.0, 0.5])
    np.testing.assert_array_equal(table.columns["x0"], [1.5, -2.25])
    spaces = tmp_path / "run.dat"
    spaces.write_text("t    x0   u0\n 0.0  1.5  2\n\n 0.1  2.0  3\n")
    table = read_table(spaces, needed=["x0", "u0"])
    np.testing.assert_array_equal(table.columns["u0"], [2.0, 3.0])


def test_blank_lines_are_skipped_and_rows_keep_their_line_numbers(tmp_path):
    path = tmp_path / "blank.csv"
    path.write_text("\nt,x0\n0,1\n\n1,2\n\n2,oops\n")
    with pytest.raises(DataError) as caught:
        read_table(path, needed=["x0"])
    assert caught.value.where == "line 7, column x0"
    assert read_table(path, needed=[]).first_row == 3


def test_an_npz_splits_two_dimensional_state_and_input_arrays(tmp_path):
    path = tmp_path / "run.npz"
    np.savez(
        path,
        t=np.arange(4) * 0.5,
        x=np.arange(8.0).reshape(4, 2),
        u=np.arange(4.0)[:, None],
        extra=np.eye(3),
    )
    table = read_table(path, needed=["x0", "x1", "u0"])
    np.testing.assert_array_equal(table.columns["x1"], [1.0, 3.0, 5.0, 7.0])
    np.testing.assert_array_equal(table.columns["u0"], [0.0, 1.0, 2.0, 3.0])
    assert "extra" not in table.available
    named = tmp_path / "named.npz"
    np.savez(named, x=np.zeros((4, 2)), t=np.arange(4.0), x0=np.ones(4), u=np.arange(4.0))
    table = read_table(named, needed=["x0", "x1", "u0"])
    np.testing.assert_array_equal(
        table.columns["x0"], np.ones(4)
    )  # the array named x0, not x's column
    np.testing.assert_array_equal(table.columns["u0"], np.arange(4.0))  # a 1-D u is u0


# --- time --------------------------------------------------------------------------------------


def test_numeric_time_is_counted_from_the_first_row(tmp_path):
    path = tmp_path / "late.csv"
    path.write_text("t,x0\n3.5,1\n3.75,2\n4.0,3\n")
    table = read_table(path, needed=["x0"])
    np.testing.assert_array_equal(table.time, [0.0, 0.25, 0.5])
    assert (table.start, table.t0) == ("3.5", 3.5)


@pytest.mark.parametrize(
    ("stamps", "seconds", "t0"),
    [
        (
            ["2024-03-01 12:00:00", "2024-03-01 12:00:00.250", "2024-03-01 12:00:01"],
            [0.0, 0.25, 1.0],
            1709294400.0,
        ),
        (
            ["2024-03-01T12:00:00+01:00", "2024-03-01T11:00:00.5Z", "2024-03-01T12:00:02+01:00"],
            [0.0, 0.5, 2.0],
            1709290800.0,
        ),
        (["2024-03-31T01:59:59+01:00", "2024-03-31T03:00:00+02:00"], [0.0, 1.0], 1711846799.0),
    ],
    ids=["naive", "time zones", "summer time"],
)
def test_date_time_stamps_are_seconds_from_the_first_sample(tmp_path, stamps, seconds, t0):
    path = tmp_path / "clock.csv"
    path.write_text("t,x0\n" + "".join(f"{stamp},{k}\n" for k, stamp in enumerate(stamps)))
    table = read_table(path, needed=["x0"])
    np.testing.assert_array_equal(table.time, seconds)
    assert table.start == stamps[0] and table.t0 == t0


def test_parquet_date_times_with_a_time_zone(tmp_path):
    path = tmp_path / "clock.parquet"
    stamps = pd.date_range("2024-03-01 12:00", periods=5, freq="20ms", tz="Europe/Paris")
    pd.DataFrame({"TimeStamp": stamps, "x0": np.arange(5.0), "label": list("abcde")}).to_parquet(
        path
    )
    table = read_table(path, needed=["x0"], columns={"t": "TimeStamp"})
    np.testing.assert_array_equal(table.time, np.arange(5) * 0.02)
    assert table.t0 == 1709290800.0 and table.start.startswith("2024-03-01 12:00:00")


# --- bad data: one DataError line naming the file and the place --------------------------------

BAD_TABLES = {
    "not a number": (
        "t,x0,u0\n0,1,2\n1,2,3\n2,abc,4\n",
        "line 4, column x0: 'abc' is not a number",
    ),
    "backwards": (
        "t,x0,u0\n4.4,1,0\n4.6,2,0\n4.5,3,0\n",
        "line 4, column t: time goes backwards (4.5 after 4.6)",
    ),
    "repeats": ("t,x0,u0\n4.4,1,0\n4.5,2,0\n4.5,3,0\n", "line 4, column t: time repeats (4.5)"),
    "time missing": (
        "t,x0,u0\n0,1,0\n,2,0\n",
        "line 3, column t: the time is missing (every row needs one)",
    ),
    "time not a number": (
        "t,x0,u0\n0,1,0\nsoon,2,0\n",
        "line 3, column t: 'soon' is not a number of seconds (the first time is)",
    ),
    "date-time not parsed": (
        "t,x0,u0\n2024-03-01 12:00:00,1,0\nlater,2,0\n",
        "line 3, column t: 'later' is not a date-time (the first time is)",
    ),
    "missing column": (
        "t,x0,heater\n0,1,2\n",
        "column u0: missing (the model needs it; columns in the file: t, x0, heater)",
    ),
    "no time column": (
        "x0,u0\n0,1\n",
        "column t: missing (every data file needs a time column; columns in the file: x0, u0)",
    ),
    "header only": ("t,x0,u0\n", "no data rows"),
    "empty": ("", "the file is empty"),
    "no header": (
        "0,1,2\n1,2,3\n",
        "line 1: no header row ('0,1,2' holds numbers; the first line names the columns)",
    ),
    "JSON": ('{"t": [0, 1], "x0": [1, 2]}\n', "not a table (a JSON document)"),
    "JSON list": ("[[0, 1], [1, 2]]\n", "not a table (a JSON document)"),
    "long cell": (
        "t,x0,u0\n0," + "w" * 80 + ",1\n",
        "line 2, column x0: '" + "w" * 37 + "...' is not a number",
    ),
}


@pytest.mark.parametrize("case", list(BAD_TABLES))
def test_bad_tables_give_one_line_naming_the_file_and_place(tmp_path, case):
    text, message = BAD_TABLES[case]
    path = tmp_path / "run1.csv"
    path.write_text(text)
    with pytest.raises(DataError) as caught:
        read_table(path, needed=["x0", "u0"])
    assert str(caught.value) == f"{path}: {message}"
    assert "\n" not in str(caught.value)


@pytest.mark.parametrize(
    ("name", "content"),
    [
        ("data.bin", bytes(np.random.default_rng(1).integers(0, 256, 3000, dtype=np.uint8))),
        ("data.csv", bytes(np.random.default_rng(2).integers(0, 256, 3000, dtype=np.uint8))),
        ("picture.png", b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR" + bytes(64)),
        ("fake.parquet", b"t,x0\n0,1\n"),
        ("fake.npz", b"t,x0\n0,1\n"),
        ("broken.npz", b"PK\x03\x04" + bytes(100)),
    ],
)
def test_files_that_are_not_tables(tmp_path, name, content):
    path = tmp_path / name
    path.write_bytes(content)
    with pytest.raises(DataError) as caught:
        read_table(path, needed=["x0"])
    assert str(caught.value).startswith(f"{path}: not a")
    assert "\n" not in str(caught.value)


def test_a_missing_file_and_a_directory(tmp_path):
    with pytest.raises(DataError, match=r"nope\.csv: no such file$"):
        read_table(tmp_path / "nope.csv", needed=["x0"])
    with pytest.raises(DataError, match=r"nope\.csv/run\.csv: no such file$"):
        read_table(tmp_path / "nope.csv" / "run.csv", needed=["x0"])
    with pytest.raises(DataError) as caught:
        read_table(tmp_path, needed=["x0"])
    assert str(caught.value) == f"{tmp_path}: is a directory, not a data file"


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs os.mkfifo")
def test_a_fifo_is_refused_without_blocking(tmp_path):
    fifo = tmp_path / "pipe.csv"
    os.mkfifo(fifo)
    outcome = []
    reader = threading.Thread(target=lambda: outcome.append(_error_of(fifo)), daemon=True)
    reader.start()
    reader.join(timeout=10)
    if reader.is_alive():  # unblock the reader before failing
        descriptor = os.open(fifo, os.O_WRONLY | os.O_NONBLOCK)
        os.close(descriptor)
        pytest.fail("reading a FIFO blocked")
    assert outcome == [f"{fifo}: not a regular file (a FIFO)"]


def _error_of(path) -> str | None:
    try:
        read_table(path, needed=["x0"])
    except DataError as error:
        return str(error)
    return None


@pytest.mark.skipif(not os.path.exists("/dev/zero"), reason="needs /dev/zero")
def test_a_device_is_refused():
    assert _error_of("/dev/zero") == "/dev/zero: not a regular file (a character device)"


def test_a_file_over_the_size_cap_is_refused_before_reading(tmp_path, monkeypatch):
    path = write_csv(tmp_path / "big.csv", {"t": np.arange(100.0), "x0": np.arange(100.0)})
    monkeypatch.setattr(data_files, "MAX_DATA_BYTES", 256)
    monkeypatch.setattr(
        data_files, "_open_table", lambda source: pytest.fail("the file was opened")
    )
    size = path.stat().st_size
    message = _error_of(path)
    assert message == (
        f"{path}: {size / 1e3:.1f} kB is more than the 256 bytes a data file may have "
        "(delay_env.data_files.MAX_DATA_BYTES)"
    )


def test_size_wording_for_a_gigabyte_file():
    assert data_messages.format_size(3_100_000_000) == "3.1 GB"
    assert data_messages.format_cap(data_files.MAX_DATA_BYTES) == "1 GiB"


def test_an_unreadable_file(tmp_path, monkeypatch):
    path = write_csv(tmp_path / "locked.csv", {"t": np.arange(3.0), "x0": np.ones(3)})

    def refuse(*args, **kwargs):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(data_files, "open", refuse, raising=False)
    assert _error_of(path) == f"{path}: cannot read the file (Permission denied)"


@pytest.mark.skipif(
    os.name != "posix" or os.geteuid() == 0, reason="file permissions do not stop root"
)
def test_a_file_without_read_permission(tmp_path):
    path = write_csv(tmp_path / "locked.csv", {"t": np.arange(3.0), "x0": np.ones(3)})
    path.chmod(0)
    assert _error_of(path) == f"{path}: cannot read the file (Permission denied)"


@pytest.mark.parametrize("suffix", [".mcap", ".rrd"])
def test_an_unfinished_log_suggests_recovering_it(tmp_path, suffix):
    from logging_tools import EpisodeLogger, read_episode

    env = EpisodeLogger(TinyPlant(episode_steps=50), tmp_path / "logs", flush_every=4)
    env.reset(seed=1)
    for _ in range(10):
        env.step(np.array([1.0, 1.0]))
    cut = tmp_path / f"cut{suffix}"
    shutil.copy(
        next(path for path in env.files if path.suffix == suffix), cut
    )  # a copy of a file being written
    env.close()
    assert not read_episode(cut, allow_incomplete=True).complete
    assert _error_of(cut) == (
        f"{cut}: the episode log was not finished by its writer; `delay-logs recover {cut}` saves "
        f"what it holds"
    )


def test_a_damaged_log_is_a_data_error(tmp_path):
    path = tmp_path / "damaged.mcap"
    path.write_bytes(data_files.MCAP_MAGIC + bytes(50))
    message = _error_of(path)
    assert message is not None and message.startswith(f"{path}: ") and "\n" not in message


def test_the_magic_bytes_match_the_log_writers():
    from logging_tools.mcap_schema import MCAP_MAGIC
    from logging_tools.rerun_adapter import RRD_MAGIC

    assert (data_files.MCAP_MAGIC, data_files.RRD_MAGIC) == (MCAP_MAGIC, RRD_MAGIC)


def test_a_log_reader_that_cannot_be_loaded(reference, monkeypatch):
    monkeypatch.setattr(data_files, "LOG_READER", "no_such_module_here:read_episode")
    message = _error_of(reference[1]["mcap"])
    expected = (
        f"{reference[1]['mcap']}: an episode log, but its reader 'no_such_module_here:read_episode'"
    )
    assert message.startswith(expected)


def test_a_parquet_without_rows_and_a_needed_column_of_text(tmp_path):
    empty = tmp_path / "empty.parquet"
    pd.DataFrame({"t": np.zeros(0), "x0": np.zeros(0)}).to_parquet(empty)
    assert _error_of(empty) == f"{empty}: no data rows"
    text = tmp_path / "text.parquet"
    pd.DataFrame({"t": [0.0, 1.0, 2.0], "x0": ["1.5", "", "high"]}).to_parquet(text)
    assert _error_of(text) == f"{text}: row 3, column x0: 'high' is not a number"


def test_npz_columns_of_different_lengths(tmp_path):
    path = tmp_path / "short.npz"
    np.savez(path, t=np.arange(4.0), x0=np.arange(3.0))
    assert _error_of(path) == f"{path}: column x0: has 3 rows, the time column 4"


# --- the error itself --------------------------------------------------------------------------


def test_data_error_is_one_line_and_pickles():
    error = DataError("run1.csv", "line 14,\ncolumn x0", "'abc'\r\nis not a number")
    assert str(error) == "run1.csv: line 14, column x0: 'abc' is not a number"
    assert isinstance(error, ValueError)
    copy = pickle.loads(pickle.dumps(error))
    assert type(copy) is DataError and str(copy) == str(error)
    assert (copy.source, copy.where, copy.reason) == (error.source, error.where, error.reason)
    assert str(DataError("run1.csv", "", "no data rows")) == "run1.csv: no data rows"


def test_nothing_in_a_file_is_evaluated(tmp_path):
    path = tmp_path / "evil.csv"
    marker = tmp_path / "evaluated"
    path.write_text(f"t,x0\n0,__import__('pathlib').Path({str(marker)!r}).touch()\n")
    assert "is not a number" in _error_of(path)
    assert not marker.exists()
    objects = tmp_path / "objects.npz"
    np.savez(objects, t=np.arange(2.0), x0=np.array([{"a": 1}, None], dtype=object))
    assert _error_of(objects).endswith(
        "column x0: missing (the model needs it; columns in the file: t)"
    )
    json.dumps(
        read_table(
            write_csv(tmp_path / "ok.csv", {"t": np.arange(2.0), "x0": np.ones(2)}), needed=["x0"]
        ).meta
    )
