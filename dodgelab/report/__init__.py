"""Reports from replay results: tables, grids, figures, Markdown/HTML/CSV/Parquet.

* :mod:`dodgelab.report.stats` — Wilson and bootstrap intervals, SD/CV (pure).
* :mod:`dodgelab.report.tables` — results -> rows, summaries, Table III/IV layouts (pure).
* :mod:`dodgelab.report.figures` — PNG figures (matplotlib Agg, deterministic).
* :mod:`dodgelab.report.html` — the document model, Markdown and self-contained HTML.
* :mod:`dodgelab.report.ablation` — ``build_report`` (files from results).

Results in, documents out: nothing here reads a recording or runs a replay (a test walks
the imports). Replaying what a report lacks is :func:`dodgelab.runner.run_ablation`; the
``report ablation`` and ``sweep`` commands are in :mod:`dodgelab.runner_cli`.
"""
