"""Wedges (`warpsph wedge`): one scene run over the Cartesian product of parameter values.

`plan_wedge` expands `--vary KEY=V1,V2,...` (TOML values, like `--set`) into variants and loads and
size-checks every one before anything starts, so a bad key or value in any variant is one SceneError.
`reserve_wedge` reserves each variant's `DIR/<scene>.<index>.usdc` and diagnostics CSV (cli.reserve_outputs:
nothing existing is replaced) and `DIR/wedge.csv`. `run_local` runs the variants in worker processes
('spawn', one CPU thread each, or one GPU each), `run_dask` on a running dask.distributed cluster. Both
run `run_variant`: the Simulation(...).run(output=...) of `warpsph run` with the same overrides, with
WARPSPH_CPU_THREADS=1, so a variant's files equal that run's bit for bit. A variant that fails is a row
with its one-line reason; the others go on. A stop (Ctrl-C) sets a flag that the running variants check
after every step: they end as `warpsph run` does when interrupted (frames kept); variants not started
are not run.

The package, one job a module (every name importable from ``warpsph.wedge``):

* ``planning``: the variants (``Variant``, ``Wedge``), ``--vary`` parsing, ``plan_wedge``,
  ``default_workers``, ``reserve_wedge``, ``release``;
* ``running``: ``run_variant`` (one variant, in a worker), ``run_local`` (worker processes),
  ``connect``, ``check_shared``, ``run_dask`` (a dask.distributed cluster);
* ``board``: ``Board`` (progress, wedge.csv, the summary table), ``read_wedge_csv``.
"""
from __future__ import annotations

from .board import Board, read_wedge_csv
from .planning import (PROCESS_BYTES, RESULT_COLUMNS, Variant, Wedge, default_workers, parse_vary, plan_wedge,
                       release, reserve_wedge, split_values)
from .running import CONNECT_TIMEOUT_S, check_shared, connect, run_dask, run_local, run_variant

__all__ = ["Board", "read_wedge_csv", "PROCESS_BYTES", "RESULT_COLUMNS", "Variant", "Wedge", "default_workers",
           "parse_vary", "plan_wedge", "release", "reserve_wedge", "split_values", "CONNECT_TIMEOUT_S",
           "check_shared", "connect", "run_dask", "run_local", "run_variant"]
