"""Reading a table of measured samples: CSV, Parquet, npz and the project's episode logs.

:func:`read_table` turns a file into a :class:`RawTable`: a time column in seconds from the first
row and one float64 column per *role*. Roles name what a column means to a model:

- ``t``: time, numeric seconds (any offset) or date-times (counted from the first row);
- ``x0``, ``x1``, ...: the states; ``xdot0``, ...: their derivatives when measured;
- ``u0``, ``u1``, ...: the inputs; ``udot0``, ...: their derivatives;
- ``truth_<name>``: the true value of the unknown ``<name>`` (for checking an estimate).

A role is looked up under its own name unless ``columns`` maps it to the file's name for it.
Only the columns asked for are converted to numbers; every other column is ignored.

Formats are recognised from the first bytes, then from the suffix: Parquet (``PAR1``), npz (a zip
archive of ``.npy`` arrays), the episode logs written by ``logging_tools.EpisodeLogger``
(``.mcap`` and ``.rrd``), else CSV-like text (``.csv``, ``.txt``, ``.tsv``, ``.dat``, ...) with a
header row and ``,``, ``;``, tab or whitespace between cells.

Cell rules: empty cells and the markers in :data:`MISSING_MARKERS` are missing (NaN), ``inf`` and
``-inf`` too (a sensor reporting overflow has no usable value); any other cell of a requested
column that is not a number is an error. Time must be known in every row and strictly increase.

Every problem with a file is a :class:`DataError`, whose message is one line naming the file and,
where it applies, the row and the column. Nothing read from a file is ever evaluated as code: no
pickle (npz arrays are loaded with ``allow_pickle=False``), no ``eval``.

Episode logs are read by a plugin named in :data:`LOG_READER` (``"module:function"``, imported
only when such a file is read, the way Gymnasium resolves entry points), so that this package
never imports another package of the project.
"""

from __future__ import annotations

import csv
import importlib
import json
import os
import re
import stat
import warnings
import zipfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .data_cells import MISSING_MARKERS, is_number, parse_numbers, parse_time
from .data_messages import (
    DataError,
    column_listing,
    describe_role,
    format_cap,
    format_size,
    quote_cell,
)

#: Largest data file read, in bytes (1 GiB); a larger file is refused before it is opened.
MAX_DATA_BYTES = 1 << 30

#: The episode-log reader, ``"module:function"``: called as ``function(path,
#: allow_incomplete=True)``
#: and returning an object with ``time`` (steps,), ``data`` (series name -> (steps, ...) array),
#: ``meta`` (dict) and ``complete`` (bool), like ``logging_tools.read_episode``.
LOG_READER = "logging_tools:read_episode"

#: The exception class (``"module:class"``) the log reader raises for a bad log.
LOG_ERROR = "logging_tools:LoggingError"

#: Cell texts (any case) that mean "no value", besides the empty cell.

CSV_SUFFIXES = (".csv", ".txt", ".tsv", ".dat")
MCAP_MAGIC = b"\x89MCAP0\r\n"
RRD_MAGIC = b"RRF2"
PARQUET_MAGIC = b"PAR1"
ZIP_MAGIC = b"PK\x03\x04"
#: Suffixes of binary formats: such a file without its format's first bytes is not a table.
BINARY_SUFFIXES = {
    ".parquet": "Parquet",
    ".pq": "Parquet",
    ".npz": "npz",
    ".mcap": "MCAP",
    ".rrd": "Rerun",
}

#: npz arrays of shape (K, n) split into the columns ``<name>0..<name>{n-1}``.
SPLIT_ARRAYS = ("x", "xdot", "u", "udot")
ROLE_PATTERN = re.compile(r"t|(?:x|xdot|u|udot)(?:0|[1-9][0-9]*)|truth_[A-Za-z_][A-Za-z0-9_]*")
NOT_A_TABLE = "not a table (not CSV, Parquet, npz or an episode log)"
WHITESPACE = r"\s+"
_SNIFF_BYTES = 1 << 18
_HEAD_BYTES = 4096
_CONTROL_BYTES = bytes([*range(0, 9), *range(14, 32), 127])


@dataclass(frozen=True, eq=False)
class RawTable:
    """The samples of a file, as read: one row per data row, not yet on a grid.

    Attributes
    ----------
    source : str
        The path as given.
    time : numpy.ndarray of float64, shape (K,)
        Seconds from the first row (``time[0] == 0.0``), strictly increasing.
    columns : dict of str to numpy.ndarray of float64, shape (K,)
        Role name (``x0``, ``u0``, ``xdot0``, ``truth_h``, ...) to its values; NaN where a cell is
        empty, a missing marker or infinite. Only the roles found in the file.
    start : str
        The first time stamp as the file writes it (``"2024-03-01 12:00:00"``, ``"3.5"``).
    t0 : float
        The first time stamp in seconds of the file's own clock (POSIX seconds for date-times;
        date-times without a time zone are taken as UTC).
    row_label : str
        ``"line"`` (CSV: rows are named by their line in the file) or ``"row"`` (1-based).
    first_row : int
        The label number of the first data row.
    meta : dict
        What the file says about itself (an episode log's metadata; Parquet key-value metadata).
    available : tuple of str
        Every column name found in the file.
    """

    source: str
    time: np.ndarray
    columns: dict[str, np.ndarray]
    start: str
    t0: float
    row_label: str
    first_row: int
    meta: dict = field(default_factory=dict)
    available: tuple[str, ...] = ()


def read_table(
    path: str | os.PathLike[str],
    *,
    needed: Sequence[str],
    optional: Sequence[str] = (),
    columns: Mapping[str, str] | None = None,
) -> RawTable:
    """Read the requested columns of a data file.

    Parameters
    ----------
    path : str or os.PathLike
        A CSV-like text file, Parquet, npz, or an ``.mcap``/``.rrd`` episode log.
    needed : sequence of str
        Roles that must be present (``"t"`` always is).
    optional : sequence of str
        Roles read when present.
    columns : mapping of str to str, optional
        Role to the file's column name (``{"t": "TimeStamp", "x0": "temperature"}``); a role not
        in it is looked up under its own name.

    Returns
    -------
    RawTable

    Raises
    ------
    DataError
        For any problem with the file or the mapping.
    """
    source = os.fspath(path) if not isinstance(path, bytes) else os.fsdecode(path)
    mapping = _check_mapping(source, columns)
    _check_regular_file(source)
    table = _open_table(source)
    for role, name in mapping.items():
        if name not in table.available:
            available = column_listing(table.available)
            raise DataError(
                source, "columns", f"{role} = {name!r} names no column of the file ({available})"
            )
    wanted = {role: mapping.get(role, role) for role in dict.fromkeys(["t", *needed, *optional])}
    for role in ["t", *needed]:
        if wanted[role] not in table.available:
            need = "every data file needs a time column" if role == "t" else "the model needs it"
            raise DataError(
                source, f"column {role}", f"missing ({need}; {column_listing(table.available)})"
            )
    present = {role: name for role, name in wanted.items() if name in table.available}
    raw = table.load(list(dict.fromkeys(present.values())), present["t"])

    def where(row: int, role: str) -> str:
        return f"{table.label(row)}, column {describe_role(role, present[role])}"

    time, start, t0 = parse_time(
        source, raw[present["t"]], lambda row: where(row, "t"), table.decimal
    )
    start = table.first_text(present["t"]) or start
    values = {}
    for role, name in present.items():
        if role == "t":
            continue
        column = raw[name]
        if len(column) != len(time):
            reason = f"has {len(column)} rows, the time column {len(time)}"
            raise DataError(source, f"column {describe_role(role, name)}", reason)
        numbers, bad_row = parse_numbers(column, table.decimal)
        if bad_row is not None:
            raise DataError(
                source, where(bad_row, role), f"{quote_cell(column[bad_row])} is not a number"
            )
        values[role] = numbers
    return RawTable(
        source=source,
        time=time,
        columns=values,
        start=start,
        t0=t0,
        row_label=table.row_label,
        first_row=table.first_row,
        meta=table.meta,
        available=table.available,
    )


# --- the file itself -------------------------------------------------------------------------


def _check_mapping(source: str, columns: Mapping[str, str] | None) -> dict[str, str]:
    if columns is None:
        return {}
    if not isinstance(columns, Mapping):
        raise DataError(
            source,
            "columns",
            f"must be a table of role = column name, got {type(columns).__name__}",
        )
    for role, name in columns.items():
        if not isinstance(role, str) or not ROLE_PATTERN.fullmatch(role):
            raise DataError(
                source,
                "columns",
                f"{role!r} is not a column role (t, x<k>, xdot<k>, u<k>, udot<k> or truth_<name>)",
            )
        if not isinstance(name, str):
            raise DataError(source, "columns", f"{role} = {name!r}: a column name must be a string")
    return dict(columns)


def _check_regular_file(source: str) -> None:
    """Refuse what is not a readable regular file of at most MAX_DATA_BYTES, without opening it."""
    try:
        status = os.stat(source)
    except (FileNotFoundError, NotADirectoryError):
        raise DataError(source, "", "no such file") from None
    except OSError as error:
        raise DataError(source, "", f"cannot read the file ({error.strerror or error})") from None
    if stat.S_ISDIR(status.st_mode):
        raise DataError(source, "", "is a directory, not a data file")
    if not stat.S_ISREG(status.st_mode):
        raise DataError(source, "", f"not a regular file ({_file_kind(status.st_mode)})")
    if status.st_size > MAX_DATA_BYTES:
        raise DataError(
            source,
            "",
            f"{format_size(status.st_size)} is more than the {format_cap(MAX_DATA_BYTES)} a "
            f"data file may have "
            "(delay_env.data_files.MAX_DATA_BYTES)",
        )


def _file_kind(mode: int) -> str:
    kinds = (
        (stat.S_ISFIFO, "a FIFO"),
        (stat.S_ISCHR, "a character device"),
        (stat.S_ISBLK, "a block device"),
    )
    kinds += ((stat.S_ISSOCK, "a socket"),)
    return next((name for test, name in kinds if test(mode)), "not a file")


def _read_bytes(source: str, size: int) -> bytes:
    try:
        with open(source, "rb") as stream:
            return stream.read(size)
    except OSError as error:
        raise DataError(source, "", f"cannot read the file ({error.strerror or error})") from None


def _open_table(source: str) -> _Table:
    head = _read_bytes(source, _HEAD_BYTES)
    if head.startswith(PARQUET_MAGIC):
        return _ParquetTable(source)
    if head.startswith(ZIP_MAGIC):
        return _NpzTable(source)
    if head.startswith(MCAP_MAGIC) or head.startswith(RRD_MAGIC):
        return _log_table(source)
    kind = BINARY_SUFFIXES.get(Path(source).suffix.lower())
    if kind is not None:
        raise DataError(source, "", f"not a {kind} file (it does not start the way one does)")
    if not head:
        raise DataError(source, "", "the file is empty")
    if any(byte in _CONTROL_BYTES for byte in head):
        raise DataError(source, "", NOT_A_TABLE)
    if head.lstrip(b"\xef\xbb\xbf \t\r\n")[:1] in (b"{", b"[") and _is_json(source):
        raise DataError(source, "", "not a table (a JSON document)")
    return _CsvTable(source)


def _is_json(source: str) -> bool:
    try:
        json.loads(_read_bytes(source, MAX_DATA_BYTES + 1))
    except ValueError:
        return False
    return True


class _Table:
    """One opened file: its column names, and the columns asked for as raw cells."""

    available: tuple[str, ...] = ()
    row_label = "row"
    first_row = 1
    decimal = "."
    meta: dict

    def load(self, names: list[str], time_name: str) -> dict[str, Any]:
        """Name -> a pandas Series or numpy array of length K (``time_name`` is the time
        column's)."""
        raise NotImplementedError

    def label(self, row: int) -> str:
        """How messages name data row ``row`` (0-based)."""
        return f"row {row + 1}"

    def first_text(self, name: str) -> str | None:
        """Column ``name``'s first cell as the file writes it, when the format keeps text."""
        return None


# --- CSV ---------------------------------------------------------------------------------------


class _CsvTable(_Table):
    """Delimited text with a header row: delimiter, decimal mark and encoding sniffed from the
    start."""

    row_label = "line"

    def __init__(self, source: str) -> None:
        self.source = source
        self.meta = {}
        sample = _read_bytes(source, _SNIFF_BYTES)
        self.encoding = "utf-8-sig"
        try:
            text = sample.decode(self.encoding)
        except UnicodeDecodeError as error:
            # A multi-byte character cut by the sample's end is still UTF-8.
            text = (
                sample[: error.start].decode(self.encoding)
                if error.start > len(sample) - 4
                else None
            )
            if text is None:
                self.encoding = "latin-1"
                text = sample.decode(self.encoding)
        lines = re.split(r"\r\n|\r|\n", text)
        if len(sample) == _SNIFF_BYTES:
            lines = lines[:-1]  # the last line may be cut
        numbered = [(number, line) for number, line in enumerate(lines, 1) if line.strip()]
        if not numbered:
            raise DataError(source, "", "the file is empty (only blank lines)")
        header_line, header = numbered[0]
        self.sep = _sniff_delimiter(header, [line for _, line in numbered[1:21]])
        names = [name.strip().lstrip("\ufeff") for name in _split(header, self.sep)]
        if all(is_number(name) for name in names):
            raise DataError(
                source,
                f"line {header_line}",
                f"no header row ({quote_cell(header)} holds numbers; "
                "the first line names the columns)",
            )
        self.names = names
        self.available = tuple(dict.fromkeys(names))
        self.decimal = _sniff_decimal(self.sep, [line for _, line in numbered[1:21]])
        self.header_line = header_line
        self.first_row = numbered[1][0] if len(numbered) > 1 else header_line + 1
        self.first_cells = (
            [cell.strip() for cell in _split(numbered[1][1], self.sep)] if len(numbered) > 1 else []
        )

    def load(self, names: list[str], time_name: str) -> dict[str, Any]:
        for name in names:
            if self.names.count(name) > 1:
                raise DataError(
                    self.source,
                    f"line {self.header_line}",
                    f"column {name!r} appears twice in the header",
                )
        positions = {name: self.names.index(name) for name in names}
        try:
            frame = self._read(positions, {position: np.float64 for position in positions.values()})
        except ValueError:
            # Date-times, or a cell that is not a number: read as text (slower) to name the cell.
            frame = self._read(positions, {})
        if len(frame) == 0:
            raise DataError(self.source, "", "no data rows")
        return {
            name: frame[position].reset_index(drop=True) for name, position in positions.items()
        }

    def _read(self, positions: dict[str, int], float_positions: dict[int, Any]) -> pd.DataFrame:
        dtypes = {position: float_positions.get(position, str) for position in positions.values()}
        spellings = (str.lower, str.upper, str.title)
        markers = [""] + [spell(marker) for marker in MISSING_MARKERS for spell in spellings]
        arguments = dict(
            sep=self.sep,
            header=0,
            names=list(range(len(self.names))),
            index_col=False,
            usecols=sorted(set(positions.values())),
            dtype=dtypes,
            keep_default_na=False,
            na_values={position: markers for position in float_positions},
            na_filter=bool(float_positions),
            decimal=self.decimal,
            encoding=self.encoding,
            engine="c",
        )
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                return pd.read_csv(self.source, **arguments)
        except pd.errors.EmptyDataError:
            raise DataError(self.source, "", "no data rows") from None
        except pd.errors.ParserError as error:
            raise DataError(self.source, "", f"cannot be read as a table ({error})") from None
        except UnicodeDecodeError:
            if self.encoding == "latin-1":
                raise DataError(self.source, "", NOT_A_TABLE) from None
            self.encoding = "latin-1"  # UTF-8 at the start only: every byte is a latin-1 character
            return self._read(positions, float_positions)
        except OSError as error:
            raise DataError(
                self.source, "", f"cannot read the file ({error.strerror or error})"
            ) from None

    def label(self, row: int) -> str:
        return f"line {self._line_of(row)}"

    def first_text(self, name: str) -> str | None:
        position = self.names.index(name)
        return self.first_cells[position] if position < len(self.first_cells) else None

    def _line_of(self, row: int) -> int:
        """The file line of data row ``row``, counting as the reader does (blank lines skipped)."""
        records = -1  # the header is the first non-blank record
        with open(self.source, encoding=self.encoding, errors="replace", newline="") as stream:
            if self.sep == WHITESPACE:
                for number, line in enumerate(stream, 1):
                    records += bool(line.strip())
                    if records == row + 1 and line.strip():
                        return number
            else:
                reader = csv.reader(stream, delimiter=self.sep)
                for record in reader:
                    if record and (len(record) > 1 or record[0].strip()):
                        records += 1
                        if records == row + 1:
                            return reader.line_num
        return self.header_line + row + 1


def _split(line: str, sep: str) -> list[str]:
    if sep == WHITESPACE:
        return line.split()
    return next(csv.reader([line], delimiter=sep), [])


def _sniff_delimiter(header: str, lines: list[str]) -> str:
    """The first of tab, ``;``, ``,``, whitespace that splits the header and every sample line
    alike."""
    candidates = ["\t", ";", ",", WHITESPACE]
    widths = {sep: len(_split(header, sep)) for sep in candidates}
    for sep in candidates:
        if widths[sep] > 1 and all(len(_split(line, sep)) == widths[sep] for line in lines):
            return sep
    best = max(candidates, key=lambda sep: widths[sep])
    return best if widths[best] > 1 else ","


def _sniff_decimal(sep: str, lines: list[str]) -> str:
    """``","`` when the separator is not a comma and the sample's numbers use decimal commas
    only."""
    if sep == ",":
        return "."
    cells = [cell.strip() for line in lines for cell in _split(line, sep)]
    commas = sum(bool(re.fullmatch(r"[+-]?\d*,\d+(?:[eE][+-]?\d+)?", cell)) for cell in cells)
    points = sum(bool(re.fullmatch(r"[+-]?\d*\.\d+(?:[eE][+-]?\d+)?", cell)) for cell in cells)
    return "," if commas and not points else "."


# --- Parquet and npz ---------------------------------------------------------------------------


class _ParquetTable(_Table):
    def __init__(self, source: str) -> None:
        import pyarrow.parquet as parquet

        self.source = source
        try:
            schema = parquet.read_schema(source)
        except Exception as error:  # pyarrow raises its own error types for a damaged file
            raise DataError(
                source, "", f"not a table (cannot be read as Parquet: {error})"
            ) from None
        self.available = tuple(schema.names)
        stored = schema.metadata or {}
        self.meta = {
            key.decode("utf-8", "replace"): value.decode("utf-8", "replace")
            for key, value in stored.items()
            if key not in (b"pandas", b"ARROW:schema")
        }

    def load(self, names: list[str], time_name: str) -> dict[str, Any]:
        try:
            frame = pd.read_parquet(self.source, columns=names)
        except Exception as error:  # pyarrow's errors for a damaged file
            raise DataError(self.source, "", f"cannot be read as Parquet ({error})") from None
        if len(frame) == 0:
            raise DataError(self.source, "", "no data rows")
        return {name: frame[name].reset_index(drop=True) for name in names}


class _NpzTable(_Table):
    """A ``.npz`` archive: each 1-D array is a column; ``x`` and the like give ``x0``, ...

    A 2-D ``x`` of shape (K, n) gives ``x0..x{n-1}``; a 1-D one is ``x`` and ``x0``. An array named
    like a role (``x0``) wins over a column of a 2-D array. Other 2-D arrays of one column are
    columns; object arrays (which need pickle) and anything else are not.
    """

    def __init__(self, source: str) -> None:
        self.source = source
        self.meta = {}
        loaded: dict[str, np.ndarray] = {}
        try:
            with np.load(source, allow_pickle=False) as archive:
                for key in archive.files:
                    try:
                        array = archive[key]
                    except ValueError:
                        continue  # an object array, which only pickle could load: not a column
                    if isinstance(array, np.ndarray):
                        loaded[key] = array
        except (OSError, ValueError, zipfile.BadZipFile, EOFError) as error:
            raise DataError(source, "", f"not a table (cannot be read as npz: {error})") from None
        self.arrays: dict[str, np.ndarray] = {}
        for key, array in loaded.items():
            if array.ndim == 1 or (
                array.ndim == 2 and array.shape[1] == 1 and key not in SPLIT_ARRAYS
            ):
                self.arrays[key] = array.reshape(-1)
        for key in SPLIT_ARRAYS:
            if key in loaded and loaded[key].ndim in (1, 2):
                block = loaded[key].reshape(len(loaded[key]), -1)
                for index in range(block.shape[1]):
                    self.arrays.setdefault(f"{key}{index}", block[:, index])
        if not self.arrays:
            raise DataError(
                source, "", "not a table (a zip archive without 1-D or 2-D numpy arrays)"
            )
        self.available = tuple(self.arrays)

    def load(self, names: list[str], time_name: str) -> dict[str, Any]:
        if len(self.arrays[time_name]) == 0:
            raise DataError(self.source, "", "no data rows")
        return {name: self.arrays[name] for name in names}


# --- episode logs ------------------------------------------------------------------------------


def _resolve(spec: str) -> Any:
    module_name, _, attribute = spec.partition(":")
    return getattr(importlib.import_module(module_name), attribute)


def _log_table(source: str) -> _Table:
    try:
        reader = _resolve(LOG_READER)
        log_error = _resolve(LOG_ERROR)
    except (ImportError, AttributeError) as error:
        reason = f"an episode log, but its reader {LOG_READER!r} cannot be loaded ({error})"
        raise DataError(source, "", reason) from None
    try:
        episode = reader(source, allow_incomplete=True)
    except log_error as error:
        raise DataError(source, "", str(error)) from None
    if not episode.complete:
        raise DataError(
            source,
            "",
            f"the episode log was not finished by its writer; `delay-logs recover {source}` saves "
            f"what it holds",
        )
    return _LogTable(source, episode)


class _LogTable(_Table):
    """An episode log as rows: the reset observation, then every step."""

    def __init__(self, source: str, episode: Any) -> None:
        self.source = source
        self.meta = dict(episode.meta)
        initial = self.meta.get("initial_observation") or {}
        steps = len(episode.time)
        reset_time = _floats(initial.get("t"), 1)[0]
        reset_time = reset_time if np.isfinite(reset_time) else 0.0
        self.columns: dict[str, np.ndarray] = {
            "t": np.concatenate([[reset_time], np.asarray(episode.time, float)])
        }
        for key in ("x", "xdot", "u", "udot"):
            series = episode.data.get(f"obs/{key}")
            if series is None:
                continue
            series = np.asarray(series, np.float64).reshape(steps, -1)
            first = _floats(initial.get(key), series.shape[1])
            for index in range(series.shape[1]):
                self.columns[f"{key}{index}"] = np.concatenate([[first[index]], series[:, index]])
        truth = episode.data.get("info/truth")
        unknowns = [str(name) for name in self.meta.get("unknowns") or ()]
        if truth is not None:
            truth = np.asarray(truth, np.float64).reshape(steps, -1)
            if len(unknowns) == truth.shape[1] and all(
                ROLE_PATTERN.fullmatch(f"truth_{name}") for name in unknowns
            ):
                for index, name in enumerate(unknowns):
                    self.columns[f"truth_{name}"] = np.concatenate([[np.nan], truth[:, index]])
        self.available = tuple(self.columns)

    def load(self, names: list[str], time_name: str) -> dict[str, Any]:
        return {name: self.columns[name] for name in names}


def _floats(values: Any, width: int) -> np.ndarray:
    """A JSON list of numbers (non-finite ones written as strings) as float64 (width,); NaN if
    unusable."""
    try:
        numbers = np.array([float(value) for value in values], np.float64)
    except (TypeError, ValueError):
        return np.full(width, np.nan)
    return numbers if numbers.shape == (width,) else np.full(width, np.nan)
