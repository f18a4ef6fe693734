"""Episode logging to Rerun (``.rrd``) and MCAP for any Gymnasium env with array observations.

- :class:`EpisodeLogger` and :class:`VectorEpisodeLogger` wrap an env (a native vector env with
  the ``NEXT_STEP`` autoreset) and write one file per episode and format as the episode runs.
- :func:`read_episode` reads either format back into an :class:`Episode`.
- A file that cannot be written (a full disk, ...) stops being written without stopping the
  run: the logger's ``failures`` lists a :class:`LogFailure` per such file.
- The ``delay-logs`` command line (:mod:`logging_tools.cli`): ``info``, ``verify``, ``convert``,
  ``view`` and ``recover``.

This package imports nothing else of the project.

Examples
--------
Log a run of an env, then read it back (both files hold the same episode)::

    env = EpisodeLogger(gym.make("delay_env/Example1-v0"), "runs", estimator=estimator)
    observation, info = env.reset(seed=7)          # claims runs/example1__algorithm_a__seed7__ep0.*
    ...                                            # env.step(...) until the episode ends
    env.close()
    episode = read_episode("runs/example1__algorithm_a__seed7__ep0.mcap")
    episode.time, episode.data["action"], episode.data["info/truth"], episode.meta["seed"]

From a shell: ``delay-logs info FILE``, ``delay-logs view runs/*.rrd``, ``delay-logs recover FILE``.
"""

import importlib
import importlib.util

#: public name -> the module that defines it (imported on first use: PEP 562)
_LAZY = {
    "Episode": ".episode",
    "EpisodeLogger": ".episode_logger",
    "LogFailure": ".failures",
    "LoggingError": ".errors",
    "NotALogFileError": ".errors",
    "VectorEpisodeLogger": ".vector_logger",
    "read_episode": ".episode",
}

__all__ = list(_LAZY)


def __getattr__(name: str):
    """The public names (and the submodules), imported when first used: PEP 562."""
    module = _LAZY.get(name)
    if module is not None:
        value = getattr(importlib.import_module(module, __name__), name)
    elif importlib.util.find_spec(f"{__name__}.{name}") is not None:
        value = importlib.import_module(f".{name}", __name__)  # as eager imports left it
    else:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})
