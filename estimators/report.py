"""The results of a comparison as tables and plots: `summary_table` (one record per estimator
and scenario), `summary_markdown` (``summary.md``), and `write_outputs` (``results.csv``,
``results.parquet``, ``summary.md`` and ``plots/<scenario>_estimates.png`` and
``plots/<scenario>_errors.png``).

The table is the one `estimators.compare.compare` returns (a pandas DataFrame of its
`estimators.compare.COLUMNS`); pandas, pyarrow and matplotlib are imported by the functions
that use them.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["canonical_json", "slug", "summary_markdown", "summary_table", "write_outputs"]


def canonical_json(value: Mapping[str, Any]) -> str:
    """`value` as JSON text with sorted keys (numpy arrays and scalars as lists and numbers,
    anything else as its str): the ``params`` and ``overrides`` columns, and labels."""

    def default(v):
        if isinstance(v, np.ndarray):
            return v.tolist()
        if isinstance(v, (np.integer, np.floating)):
            return v.item()
        return str(v)

    return json.dumps(dict(value), sort_keys=True, default=default)


def slug(text: str) -> str:
    """`text` as a short file-name-safe piece (at most 60 characters)."""
    return re.sub(r"[^A-Za-z0-9_.=-]+", "_", text).strip("_")[:60]


def _label(estimator: str, params: str, overrides: str) -> str:
    extra = {**json.loads(params), **json.loads(overrides)}
    if not extra:
        return estimator
    return estimator + " " + ", ".join(f"{k}={v}" for k, v in sorted(extra.items()))


def _fmt(value: float, digits: int = 3) -> str:
    if value is None or not np.isfinite(value):
        return "-"
    if value == 0.0:
        return "0"
    if abs(value) >= 1e4 or abs(value) < 1e-3:
        return f"{value:.{digits - 1}e}"
    return f"{value:.{digits}g}"


def _median_iqr(values: np.ndarray) -> str:
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return "-"
    q1, q2, q3 = np.quantile(v, [0.25, 0.5, 0.75])
    return f"{_fmt(q2)} [{_fmt(q1)}, {_fmt(q3)}]"


def summary_table(table) -> list[dict[str, Any]]:
    """One record per (scenario, estimator, params, overrides): medians, quartiles, counts."""
    records = []
    keys = ["scenario", "overrides", "estimator", "params"]
    for (scenario, overrides, estimator, params), group in table.groupby(keys, sort=False):
        applicable = bool(group["applicable"].all())
        status = (
            group["status"].iloc[0]
            if (group["status"] == group["status"].iloc[0]).all()
            else ",".join(sorted(set(group["status"])))
        )
        rec = {
            "scenario": scenario,
            "estimator": estimator,
            "params": params,
            "overrides": overrides,
            "label": _label(estimator, params, overrides),
            "applicable": applicable,
            "status": status,
            "reason": group["reason"].iloc[0] if not applicable or status == "error" else "",
            "seeds": int(len(group)),
            "converged": int(np.isfinite(group["t_converged"]).sum()),
        }
        for col in ("t_converged", "final_error", "iae", "chattering", "steps_per_second"):
            v = group[col].to_numpy(dtype=float)
            v = v[np.isfinite(v)]
            rec[f"{col}_median"] = float(np.median(v)) if v.size else None
            rec[f"{col}_q1"] = float(np.quantile(v, 0.25)) if v.size else None
            rec[f"{col}_q3"] = float(np.quantile(v, 0.75)) if v.size else None
        records.append(rec)
    return records


def summary_markdown(table) -> str:
    """The Markdown summary: per scenario variant, a table of the estimators."""
    lines = [
        "# Comparison summary",
        "",
        "Median [inter-quartile range] over seeds. t_converged: first time after which "
        "every unknown stays within max(1 % of its truth, 0.1 % of its range) (converged "
        "seeds / seeds). final error and IAE are normalised by each unknown's range; "
        "chattering is the std of the estimate over the last 20 % over its range.",
        "",
    ]
    keys = ["scenario", "overrides"]
    for (scenario, overrides), group in table.groupby(keys, sort=False):
        title = scenario if overrides == "{}" else f"{scenario} {overrides}"
        unknowns = group["unknowns"].iloc[0]
        lines += [
            f"## {title}",
            "",
            f"unknowns: {unknowns}; seeds: {group['seed'].nunique()}",
            "",
            "| estimator | converged | t_converged (s) | final error | IAE (s) | "
            "chattering | steps/s |",
            "|---|---|---|---|---|---|---|",
        ]
        for (estimator, params), sub in group.groupby(["estimator", "params"], sort=False):
            label = _label(estimator, params, "{}")
            if not sub["applicable"].all():
                reason = " ".join(str(sub["reason"].iloc[0]).split()).replace("|", "/")
                lines.append(f"| {label} | not applicable: {reason} | | | | | |")
                continue
            if (sub["status"] == "error").all():
                reason = " ".join(str(sub["reason"].iloc[0]).split()).replace("|", "/")
                lines.append(f"| {label} | error: {reason} | | | | | |")
                continue
            conv = int(np.isfinite(sub["t_converged"]).sum())
            rates = sub["steps_per_second"].to_numpy(dtype=float)
            sps = (
                float(np.median(rates[np.isfinite(rates)]))
                if np.isfinite(rates).any()
                else math.nan
            )
            lines.append(
                f"| {label} | {conv}/{len(sub)} | {_median_iqr(sub['t_converged'])} | "
                f"{_median_iqr(sub['final_error'])} | {_median_iqr(sub['iae'])} | "
                f"{_median_iqr(sub['chattering'])} | {_fmt(sps)} |"
            )
        lines.append("")
    return "\n".join(lines)


def _plot_scenario(
    name: str, entries: list[tuple[str, dict]], path_est: Path, path_err: Path
) -> None:
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    unknowns = entries[0][1]["unknowns"]
    U = len(unknowns)
    for kind, path in (("estimate", path_est), ("error", path_err)):
        fig, axes = plt.subplots(U, 1, figsize=(8, 2.6 * U + 0.6), sharex=True, squeeze=False)
        colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
        for e, (label, s) in enumerate(entries):
            color = colors[e % len(colors)]
            for c in range(U):
                ax = axes[c, 0]
                q = s[kind][:, :, c]
                if kind == "error":
                    q = np.maximum(q, 1e-12)
                ax.plot(s["t"], q[1], color=color, lw=1.2, label=label if c == 0 else None)
                ax.fill_between(s["t"], q[0], q[2], color=color, alpha=0.2, lw=0)
        for c in range(U):
            ax = axes[c, 0]
            if kind == "estimate":
                s0 = entries[0][1]
                ax.plot(s0["t"], s0["truth"][:, c], "k--", lw=1, label="truth" if c == 0 else None)
                ax.set_ylabel(unknowns[c])
            else:
                upper = np.concatenate([s["error"][2, :, c] for _, s in entries])
                upper = upper[np.isfinite(upper)]  # none without a truth (recorded data)
                top = max(float(upper.max()) if upper.size else 1e-11, 1e-11)
                ax.set_ylim(0.5e-12, 2.0 * top if np.isfinite(top) else 1.0)
                ax.set_yscale("log")
                ax.set_ylabel(f"|{unknowns[c]} error| / range")
            ax.grid(True, alpha=0.3)
        axes[-1, 0].set_xlabel("t (s)")
        what = (
            "Estimates (median, 10-90 % band over seeds)"
            if kind == "estimate"
            else "Normalised estimation error (median, 10-90 % band over seeds)"
        )
        axes[0, 0].set_title(f"{name}: {what}", fontsize=10)
        axes[0, 0].legend(fontsize=7, loc="best")
        fig.tight_layout()
        fig.savefig(path, dpi=110)
        plt.close(fig)


def write_outputs(table, results: Sequence[dict], cells: Sequence[Any], out) -> list[Path]:
    """Write results.csv, results.parquet, summary.md and the plots into `out` (`cells` are the
    `estimators.compare.Cell` objects of `results`, in the same order); a file that
    cannot be written (a full disk, ...) is skipped, its one-line reason added to
    ``table.attrs["write_errors"]``. Returns the files written."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    errors = table.attrs.setdefault("write_errors", [])
    written: list[Path] = []

    def write(path: Path, save) -> None:
        try:
            save(path)
            written.append(path)
        except OSError as exc:
            errors.append(f"cannot write {path}: {exc.strerror or exc}")

    write(out / "results.csv", lambda p: table.to_csv(p, index=False))
    write(out / "results.parquet", lambda p: table.to_parquet(p, index=False))
    write(out / "summary.md", lambda p: p.write_text(summary_markdown(table), encoding="utf-8"))
    files = written
    by_scenario: dict[str, list[tuple[str, dict]]] = {}
    for cell, res in zip(cells, results, strict=True):
        if res["series"] is None:
            continue
        label = _label(cell.estimator, canonical_json(cell.params), canonical_json(cell.overrides))
        by_scenario.setdefault(cell.scenario.name, []).append((label, res["series"]))
    plots = out / "plots"
    for name, entries in by_scenario.items():
        # variants with other unknowns (an override of [unknown]) go to their own figure
        first = entries[0][1]["unknowns"]
        same = [e for e in entries if e[1]["unknowns"] == first]
        plots.mkdir(exist_ok=True)
        pe, pr = plots / f"{slug(name)}_estimates.png", plots / f"{slug(name)}_errors.png"
        try:
            _plot_scenario(name, same, pe, pr)
            files += [pe, pr]
        except OSError as exc:
            errors.append(f"cannot write the plots of {name} in {plots}: {exc.strerror or exc}")
    return files
