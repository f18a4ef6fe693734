"""Episode logging to Rerun (``.rrd``) and MCAP for any Gymnasium env with array observations.

- :class:`EpisodeLogger` and :class:`VectorEpisodeLogger` wrap an env (a native vector env with
  the ``NEXT_STEP`` autoreset) and write one file per episode and format as the episode runs.
- :func:`read_episode` reads either format back into an :class:`Episode`.
- The ``delay-logs`` command line (:mod:`logging_tools.cli`): ``info``, ``verify``, ``convert``,
  ``view`` and ``recover``.

This package imports nothing else of the project.
"""

from .episode import Episode, read_episode
from .errors import LoggingError
from .wrappers import EpisodeLogger, VectorEpisodeLogger

__all__ = ["Episode", "EpisodeLogger", "LoggingError", "VectorEpisodeLogger", "read_episode"]
