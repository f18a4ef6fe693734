"""The generated right-hand side compiled and cached: one module per structure on disk.

`compile_structure` writes the source of `delay_env.codegen.generate_source` to
``<cache>/rhs_<key>.py`` (the key a digest of the structure) unless a whole one is there already
(then sympy is not even imported), imports it, and numba compiles its two C callbacks, caching
the machine code next to it (numba's own cache, ``cache=True``). A structure seen before in this
process costs nothing; one seen before on this machine loads from numba's cache in
milliseconds; a new one compiles in a second or two.

The cache directory is ``$DELAY_ID_CACHE_DIR`` when set, else ``$XDG_CACHE_HOME/delay-id`` or
``~/.cache/delay-id``, with a ``generated`` folder inside. When it cannot be written, a
temporary directory is used for the session instead (with a warning): nothing is lost but the
reuse across runs.
"""

from __future__ import annotations

import importlib.util
import os
import sys
import tempfile
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import numba as nb

from .callbacks import PYTHON_CALLBACKS
from .structure import Structure, unsealed

#: environment variable naming the cache directory
CACHE_ENV = "DELAY_ID_CACHE_DIR"


@dataclass(frozen=True)
class CompiledRHS:
    """A structure's compiled code, alive for the process.

    Attributes
    ----------
    key : str
        The structure's digest (`Structure.key`).
    path : Path
        The generated module's file.
    source : str
        Its text (what `delay-id show-code` prints).
    delay_address, rhs_address : int
        Machine-code addresses of ``delay`` and ``rhs`` (`delay_env.core.nonlinear`).
    seconds : float
        What importing and compiling (or loading from numba's cache) took.
    module : object
        The imported module (it owns the compiled code: kept alive with this record).
    """

    key: str
    path: Path
    source: str
    delay_address: int
    rhs_address: int
    seconds: float
    module: object


_COMPILED: dict[str, CompiledRHS] = {}
_FALLBACK_DIR: list[Path] = []


def cache_dir() -> Path:
    """Where generated modules are written (see the module docstring)."""
    root = os.environ.get(CACHE_ENV)
    if root:
        return Path(root) / "generated"
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg) if xdg else Path.home() / ".cache"
    return base / "delay-id" / "generated"


def _writable_dir() -> Path:
    """`cache_dir`, created; a session's temporary directory when it cannot be written."""
    if _FALLBACK_DIR:
        return _FALLBACK_DIR[0]
    target = cache_dir()
    try:
        target.mkdir(parents=True, exist_ok=True)
        probe = target / f".probe-{os.getpid()}"
        probe.write_text("")
        probe.unlink()
        return target
    except OSError as exc:
        fallback = Path(tempfile.mkdtemp(prefix="delay-id-generated-"))
        warnings.warn(
            f"{target}: cannot write generated code there ({exc.strerror or exc}); using "
            f"{fallback} for this session (set {CACHE_ENV} to a writable directory)",
            RuntimeWarning,
            stacklevel=3,
        )
        _FALLBACK_DIR.append(fallback)
        return fallback


def _write_once(path: Path, source: str) -> None:
    """Write `source` to `path` unless it already holds it (an unchanged file keeps numba's
    cache of it valid); atomically, so that concurrent processes never read half a file."""
    try:
        if path.read_text() == source:
            return
    except (OSError, UnicodeDecodeError):
        pass
    tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
    tmp.write_text(source)
    os.replace(tmp, path)


def _cached_source(path: Path) -> str | None:
    """The module generated earlier at `path`, or None when there is none or it is not whole
    (its last line holds the digest of the others: `delay_env.structure.sealed`)."""
    try:
        return unsealed(path.read_text())
    except (OSError, UnicodeDecodeError):
        return None


def compile_structure(structure: Structure, comments: tuple[str, ...] = ()) -> CompiledRHS:
    """The compiled code of `structure` (generated, written and compiled on first use)."""
    key = structure.key
    if key in _COMPILED:
        return _COMPILED[key]
    path = _writable_dir() / f"rhs_{key}.py"
    source = _cached_source(path)
    if source is None:
        from .codegen import generate_source  # sympy: only to generate new code

        source = generate_source(structure, comments)
        _write_once(path, source)
    start = time.perf_counter()
    name = f"delay_env_generated_rhs_{key}"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    if nb.config.DISABLE_JIT:  # the plain functions, called by `delay_env.core.nonlinear`
        delay_address, rhs_address = id(module.delay), id(module.rhs)
        PYTHON_CALLBACKS[delay_address] = module.delay
        PYTHON_CALLBACKS[rhs_address] = module.rhs
    else:
        delay_address = module.delay_callback.address
        rhs_address = module.rhs_callback.address
    compiled = CompiledRHS(
        key=key,
        path=path,
        source=source,
        delay_address=int(delay_address),
        rhs_address=int(rhs_address),
        seconds=time.perf_counter() - start,
        module=module,
    )
    _COMPILED[key] = compiled
    return compiled
