"""Batch sweeps: many runs of one base scenario over a parameter spec, in parallel, resumable.

A sweep is a base scenario and a :class:`SweepSpec`: parameters by dotted path (the same
overrides as ``--set``) taken as a full grid, as zipped lists, or as seeded random samples
from ranges, times ``seeds`` values of ``simulation.seed``. The runs are the product of the
blocks present::

    grid (every combination) x zip (one row at a time) x random samples x seeds

Each run is named by its id, the digest of its resolved scenario
(:meth:`pmform.Scenario.digest`: the data, pmform's version and, for a Python scenario, the
code of its file and of the modules it imports from its folder), and written to its own
folder by the sweep process under a temporary name renamed into place when complete. The
output folder holds::

    sweep.toml     the spec, rerunnable: pmform sweep OUT/sweep.toml
    base.toml      the resolved base scenario the spec applies to
    results.csv    one row per run: run id, parameters, simulation.seed, every metric, error
    summary.png    success rate, agent-obstacle contacts and time to goal over the parameters
    runs/<id>/     scenario.toml, metrics.json, contacts.csv (+ result.npz, trajectory.png,
                   metrics.png with full=True; + error.txt when the run raised)

The output folder must be new, empty, or a sweep folder pmform wrote (which is resumed); it
and its ``runs/`` carry pmform's marker (see :mod:`pmform.output.folders`), and anything else there
is refused before any run starts.

``results.csv`` is rebuilt from the run folders at the end of every sweep, so it can never
disagree with them. Running the same sweep again skips every run whose folder exists (a
changed script or helper module changes the ids, so those runs run again); a killed sweep
loses nothing that finished and leaves no half-written run folder. A run that raises is
recorded with status ``"error"`` and its error text, a diverged one with status
``"diverged"``; the sweep goes on and reports them at the end.

Bad input stops a sweep before any run, in one line: a bad spec, sweep file or option
(``--workers``, ``--dask``), an output folder another sweep is writing to, or attached code
that worker processes cannot receive is a :class:`~pmform.errors.SweepError`; a swept or
fixed value that the scenario refuses (an unknown key, ``control.beta = -1``) is a
:class:`~pmform.errors.ScenarioError` naming the spec's source.

Examples
--------
>>> import pmform
>>> spec = SweepSpec(grid={"control.alpha": [0.5, 1.0]}, seeds=2)
>>> runs = spec.plan(pmform.load_scenario(pmform.PAPER_SCENARIO))
>>> [run.params for run in runs]  # doctest: +NORMALIZE_WHITESPACE
[{'control.alpha': 0.5, 'simulation.seed': 0}, {'control.alpha': 0.5, 'simulation.seed': 1},
 {'control.alpha': 1.0, 'simulation.seed': 0}, {'control.alpha': 1.0, 'simulation.seed': 1}]

Rooms: :mod:`~pmform.sweeps.spec` (what is swept, sweep files), :mod:`~pmform.sweeps.store`
(the folder on disk), :mod:`~pmform.sweeps.runner` (running, :func:`sweep`),
:mod:`~pmform.sweeps.report` (table and plot), :mod:`~pmform.sweeps.command`
(``pmform sweep``), :mod:`~pmform.sweeps.executors` (where runs execute).

May import: everything below it (:mod:`pmform.sim`, :mod:`pmform.output`,
:mod:`pmform.scenario`, :mod:`pmform.core`), and Dask when asked for.
"""

from .report import FAILED_STATUSES, SUMMARY_METRICS, aggregate, format_table, plot_summary
from .runner import Tally, execute, run_one, sweep
from .spec import SEED, Run, SweepSpec, is_sweep_file, load_sweep, parse_values
from .store import collect

__all__ = ["FAILED_STATUSES", "SEED", "SUMMARY_METRICS", "Run", "SweepSpec", "Tally",
           "aggregate", "collect", "execute", "format_table", "is_sweep_file", "load_sweep",
           "parse_values", "plot_summary", "run_one", "sweep"]
