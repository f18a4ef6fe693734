"""Gymnasium wrappers that stream every episode into one ``.rrd`` and one ``.mcap`` file.

:class:`EpisodeLogger` (:mod:`logging_tools.episode_logger`) wraps a single env,
:class:`VectorEpisodeLogger` (:mod:`logging_tools.vector_logger`) a native
``gymnasium.vector.VectorEnv`` with the ``NEXT_STEP`` autoreset. Both copy each step into the
column buffers of :mod:`logging_tools.buffers` and write them as columns every ``flush_every``
steps, at the end of an episode, on ``close()``, on an exception and at interpreter exit
(:mod:`logging_tools.logger_core`). Memory is bounded by the buffers whatever the episode's
length.
"""

from __future__ import annotations

from .buffers import MAX_FLUSH_EVERY
from .episode_logger import EpisodeLogger
from .logger_core import DEFAULT_FLUSH_EVERY
from .vector_logger import VectorEpisodeLogger

__all__ = ["DEFAULT_FLUSH_EVERY", "MAX_FLUSH_EVERY", "EpisodeLogger", "VectorEpisodeLogger"]
