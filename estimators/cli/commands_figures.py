"""``delay-id figures``: the paper's figures 2-7 and 9-12 (`estimators.figures`) as PNG files."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

from .usage import require

__all__ = ["add_figures_parser", "cmd_figures"]


def cmd_figures(args) -> int:
    """``delay-id figures --out DIR``: exit 0, or 2 when DIR cannot be written."""
    out = Path(args.out)
    require("delay-id figures", "plot", "matplotlib")
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        print(f"delay-id figures: --out {out}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    from estimators.figures import make_figures

    for path in make_figures(out):
        print(f"wrote {path}")
    return 0


def add_figures_parser(subparsers) -> Any:
    """Add ``delay-id figures`` to an argparse subparsers object; sets ``func``."""
    p = subparsers.add_parser(
        "figures",
        help="regenerate the paper's figures 2-7 and 9-12 as PNG files",
        description="Run Algorithm A on Examples 1-3 and draw the paper's figures 2-7 and 9-12.",
    )
    p.add_argument(
        "--out", default="figures", metavar="DIR", help="where the PNG files go (./figures)"
    )
    p.set_defaults(func=cmd_figures)
    return p
