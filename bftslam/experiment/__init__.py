"""Experiment suites run in process: ``suite`` (TOML grids), ``single`` (one seeded run scored
in every mode), ``runner`` (worker processes, progress, outputs), ``results`` (rows, CSV/JSON),
``figures`` and ``report`` (report.md against the thesis)."""
