"""gyro_uq.stats: the one statistics engine, pure numpy/scipy (imports nothing else from gyro_uq, no ROS).

The online node, the bag analysis, the merge tool and the study all use these modules:

- :mod:`~gyro_uq.stats.moments` — count/mean/M2 (:class:`RunningMoments`), the one Chan combine rule
  (:func:`chan_combine`), moments grouped by key;
- :mod:`~gyro_uq.stats.fits` — least-squares bias and scale factor, from arrays or from mergeable bivariate
  moments;
- :mod:`~gyro_uq.stats.convergence` — estimates over growing sample counts and the convergence criterion;
- :mod:`~gyro_uq.stats.intervals` — stamp quantisation to time indices and run-length sets of them;
- :mod:`~gyro_uq.stats.counters` — per-stream arrival and loss bookkeeping;
- :mod:`~gyro_uq.stats.axes` — single-axis (``z``) or triad (``xyz``) devices and their per-axis channels;
- :mod:`~gyro_uq.stats.stores` — the accumulator's storage (truth, keyed moments, fit moments, ensemble rows);
- :mod:`~gyro_uq.stats.accumulator` — :class:`UqAccumulator` and :class:`UqSettings`, the UQ node's engine;
- :mod:`~gyro_uq.stats.segments`, :mod:`~gyro_uq.stats.liveness`, :mod:`~gyro_uq.stats.resume` — restarts,
  silent streams, and the samples of a resumed stream held until it is known which segment they start;
- :mod:`~gyro_uq.stats.allan` — Allan deviation and noise terms;
- :mod:`~gyro_uq.stats.summary` — the markdown text of a summary.

``_checks`` holds the input validation the modules share.
"""

__all__ = [
    "accumulator",
    "allan",
    "axes",
    "convergence",
    "counters",
    "fits",
    "intervals",
    "liveness",
    "moments",
    "resume",
    "segments",
    "stores",
    "summary",
]
