"""Sweeps: thousands of closed-loop runs, on this machine or on a Ray cluster, from one file.

=====================  ==========================================================================
module                 what it does
=====================  ==========================================================================
``file``               reads and checks a sweep file: a base, fixed parameters, axes (:class:`Sweep`)
``params``             the key paths a sweep can set: the base stack's keys and the run's own
``bases``              the bases: a stack file, or the experiments ``table1`` and ``push``
``runs``               the runs of a sweep (:class:`RunSpec`) and :func:`run_one`, a pure function of one
``engines``            where runs execute: ``local`` (a process pool) or ``ray`` (Ray tasks)
``table``              the result table (Parquet and CSV), written as runs finish
``driver``             :func:`run_sweep`: skip what the table holds, run the rest, write the table
``report``             :func:`write_report`: box plots, survival maps and a markdown summary
``cli``                ``wbc sweep FILE`` and ``wbc sweep report DIR``
=====================  ==========================================================================

Typical use::

    from wbc.sweep import load_sweep, run_sweep, write_report
    sweep = load_sweep("sweeps/push_map.yaml")
    run_sweep(sweep, Path("push_map"), engine="ray")
    write_report(Path("push_map"))

pyarrow (the table) is imported when a table is read or written, Ray only by the ``ray`` engine,
matplotlib only when the report draws.
"""

from __future__ import annotations

from wbc.sweep.driver import SweepResult, run_sweep
from wbc.sweep.file import Sweep, load_sweep
from wbc.sweep.report import write_report
from wbc.sweep.runs import RunSpec, expand, run_one

__all__ = ["RunSpec", "Sweep", "SweepResult", "expand", "load_sweep", "run_one", "run_sweep", "write_report"]
