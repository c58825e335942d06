"""Many runs of one scenario: sweep specs, run folders named by digest, executors (local
processes or Dask), the results table and its summary plot.

May import: everything below it (:mod:`pmform.sim`, :mod:`pmform.output`,
:mod:`pmform.scenario`, :mod:`pmform.core`), and Dask when asked for.
"""
