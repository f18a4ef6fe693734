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

from .episode import Episode, read_episode
from .errors import LoggingError, NotALogFileError
from .failures import LogFailure
from .wrappers import EpisodeLogger, VectorEpisodeLogger

__all__ = [
    "Episode",
    "EpisodeLogger",
    "LogFailure",
    "LoggingError",
    "NotALogFileError",
    "VectorEpisodeLogger",
    "read_episode",
]
