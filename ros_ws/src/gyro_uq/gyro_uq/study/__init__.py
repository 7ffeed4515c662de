"""The thesis' uncertainty-quantification study as one reproducible command (``gyro_study``), and beyond it.

Modules, one concern each:

- :mod:`~gyro_uq.study.config` — operating points, uncertain inputs, budgets, criterion, thesis numbers.
- :mod:`~gyro_uq.study.carrier` — carrier-resolution Monte Carlo reduced chunk by chunk to peak envelopes.
- :mod:`~gyro_uq.study.convergence` — points and paths needed by a stated criterion; autocorrelation time.
- :mod:`~gyro_uq.study.robustness` — thesis §2.5.3/§4.5.2: temporal, ensemble and path convergence.
- :mod:`~gyro_uq.study.steady_state` — exact steady-state outputs, bias and scale factor.
- :mod:`~gyro_uq.study.sensitivity` — σ_out against σ_in, slopes with bootstrap intervals.
- :mod:`~gyro_uq.study.frequency_response` — |Q2/Q1|, |Q2/F1|, peak search and peak statistics.
- :mod:`~gyro_uq.study.qmc` — quasi-Monte Carlo against Monte Carlo at equal budget.
- :mod:`~gyro_uq.study.sobol` — Sobol' indices of bias and scale factor.
- :mod:`~gyro_uq.study.results`, :mod:`~gyro_uq.study.plots`, :mod:`~gyro_uq.study.report` — output.
- :mod:`~gyro_uq.study.runner`, :mod:`~gyro_uq.study.cli` — orchestration and command line.
- :mod:`~gyro_uq.study.threads` — single-threaded OpenBLAS while the study runs.
"""

from gyro_uq.study.cli import main

__all__ = ["main"]
