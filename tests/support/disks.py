"""A small disk that fills up: a tmpfs mounted for a test (root only), to show what a full disk
does to a run."""

from __future__ import annotations

import contextlib
import subprocess
from pathlib import Path

import pytest


@contextlib.contextmanager
def small_tmpfs(mount_point: Path, size: str = "64k"):
    """Mount a tmpfs of `size` on `mount_point` (created) for the block; skip the test with
    the reason when it cannot be mounted (not root, no mount command)."""
    mount_point.mkdir(parents=True, exist_ok=True)
    try:
        result = subprocess.run(
            ["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(mount_point)],
            capture_output=True,
            text=True,
        )
    except OSError as error:
        pytest.skip(f"cannot mount a tmpfs: {error}")
    if result.returncode != 0:
        pytest.skip(
            f"cannot mount a tmpfs: {(result.stderr or result.stdout).strip() or result.returncode}"
        )
    try:
        yield mount_point
    finally:
        if subprocess.run(["umount", str(mount_point)], capture_output=True).returncode != 0:
            subprocess.run(["umount", "--lazy", str(mount_point)], check=True)  # files still open
