"""Cells to numbers: time columns (seconds, numbers or date-times) and value columns, with the
missing markers and the first cell that is not a number named."""

from __future__ import annotations

import warnings
from collections.abc import Callable
from typing import Any

import numpy as np
import pandas as pd

from .data_messages import DataError, quote_cell

#: Cell texts read as a missing value (NaN), in any case.
MISSING_MARKERS = ("nan", "-nan", "na", "n/a", "null", "none", "#n/a")


def parse_time(
    source: str, raw: Any, where: Callable[[int], str], decimal: str = "."
) -> tuple[np.ndarray, str, float]:
    """Seconds from the first row (K,), the first stamp as written, and its value in seconds."""
    series = pd.Series(raw).reset_index(drop=True)
    if len(series) == 0:
        raise DataError(source, "", "no data rows")
    if pd.api.types.is_datetime64_any_dtype(series):
        texts = _Spelling(series, str)
        _refuse_missing_time(source, series.isna().to_numpy(), where)
        stamps = series
    elif pd.api.types.is_numeric_dtype(series) and not pd.api.types.is_bool_dtype(series):
        numbers = series.to_numpy(np.float64, na_value=np.nan)
        _refuse_missing_time(source, np.isnan(numbers), where)
        texts = _Spelling(numbers, lambda number: repr(float(number)))
        return _seconds_from_numbers(source, numbers, texts, where)
    else:
        texts = _texts(series)
        _refuse_missing_time(source, _is_missing_text(texts), where)
        spelled = texts.str.replace(",", ".", regex=False) if decimal == "," else texts
        numbers = pd.to_numeric(spelled, errors="coerce").to_numpy(np.float64, na_value=np.nan)
        if not np.isnan(numbers[0]):
            bad = np.flatnonzero(np.isnan(numbers))
            if bad.size:
                row = int(bad[0])
                reason = f"{quote_cell(texts[row])} is not a number of seconds (the first time is)"
                raise DataError(source, where(row), reason)
            return _seconds_from_numbers(source, numbers, texts, where)
        stamps = _parse_datetimes(texts)
        bad = np.flatnonzero(stamps.isna().to_numpy())
        if bad.size:
            row = int(bad[0])
            kind = (
                "a time (seconds or a date-time)" if row == 0 else "a date-time (the first time is)"
            )
            raise DataError(source, where(row), f"{quote_cell(texts[row])} is not {kind}")
    nanoseconds = _nanoseconds(stamps)
    _refuse_unordered(source, nanoseconds, texts, where)
    return (
        (nanoseconds - nanoseconds[0]).astype(np.float64) / 1e9,
        str(texts[0]),
        float(nanoseconds[0]) / 1e9,
    )


def _seconds_from_numbers(
    source: str, numbers: np.ndarray, texts: Any, where: Callable[[int], str]
) -> tuple[np.ndarray, str, float]:
    infinite = np.flatnonzero(~np.isfinite(numbers))
    if infinite.size:
        row = int(infinite[0])
        raise DataError(source, where(row), f"{quote_cell(texts[row])} is not a finite time")
    _refuse_unordered(source, numbers, texts, where)
    return numbers - numbers[0], str(texts[0]), float(numbers[0])


def _refuse_missing_time(source: str, missing: np.ndarray, where: Callable[[int], str]) -> None:
    rows = np.flatnonzero(missing)
    if rows.size:
        raise DataError(source, where(int(rows[0])), "the time is missing (every row needs one)")


def _refuse_unordered(
    source: str, stamps: np.ndarray, texts: Any, where: Callable[[int], str]
) -> None:
    steps = np.diff(stamps)
    bad = np.flatnonzero(steps <= 0)
    if bad.size:
        row = int(bad[0]) + 1
        if steps[row - 1] == 0:
            raise DataError(source, where(row), f"time repeats ({texts[row]})")
        raise DataError(
            source, where(row), f"time goes backwards ({texts[row]} after {texts[row - 1]})"
        )


class _Spelling:
    """Row -> a cell as text, made only for the rows a message quotes."""

    def __init__(self, values: Any, spell: Callable[[Any], str]) -> None:
        self.values, self.spell = values, spell

    def __getitem__(self, row: int) -> str:
        return self.spell(self.values[row])


def _parse_datetimes(texts: pd.Series) -> pd.Series:
    """Date-time texts as UTC stamps (NaT where unparseable); one format first, then each on its
    own."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        stamps = pd.to_datetime(texts, errors="coerce", utc=True)
        if stamps.isna().any():
            stamps = pd.to_datetime(texts, errors="coerce", utc=True, format="mixed")
    return stamps


def _nanoseconds(stamps: pd.Series) -> np.ndarray:
    """int64 nanoseconds since 1970 (UTC; naive stamps are taken as UTC), shape (K,)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        utc = pd.to_datetime(stamps, utc=True).dt.tz_localize(None).dt.as_unit("ns")
    return utc.to_numpy().view(np.int64)


def parse_numbers(raw: Any, decimal: str = ".") -> tuple[np.ndarray, int | None]:
    """float64 (K,) with NaN for missing and infinite cells, and the first row that is not a
    number."""
    series = pd.Series(raw).reset_index(drop=True)
    if pd.api.types.is_bool_dtype(series) or (
        pd.api.types.is_numeric_dtype(series) and not pd.api.types.is_complex_dtype(series)
    ):
        numbers = series.to_numpy(np.float64, na_value=np.nan)
    elif pd.api.types.is_object_dtype(series) or pd.api.types.is_string_dtype(series):
        texts = _texts(series)
        missing = _is_missing_text(texts)
        if decimal == ",":
            texts = texts.str.replace(",", ".", regex=False)
        numbers = pd.to_numeric(texts.where(~missing, "nan"), errors="coerce").to_numpy(
            np.float64, na_value=np.nan
        )
        bad = np.flatnonzero(np.isnan(numbers) & ~missing)
        if bad.size:
            return numbers, int(bad[0])
    else:
        present = np.flatnonzero(~series.isna().to_numpy())
        return np.full(len(series), np.nan), int(present[0]) if present.size else 0
    numbers = numbers.copy()
    numbers[~np.isfinite(numbers)] = np.nan
    return numbers, None


def _texts(series: pd.Series) -> pd.Series:
    """Each cell as stripped text, ``""`` for a null one (object dtype)."""
    return series.astype(object).where(series.notna(), "").astype(str).str.strip().astype(object)


def _is_missing_text(texts: pd.Series) -> np.ndarray:
    lowered = texts.str.lower()
    return ((texts == "") | lowered.isin(MISSING_MARKERS)).to_numpy(bool)


def is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True
