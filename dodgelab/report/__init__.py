"""Reports from replay results: tables, grids, figures, Markdown/HTML/CSV/Parquet.

* :mod:`dodgelab.report.stats` — Wilson and bootstrap intervals, SD/CV (pure).
* :mod:`dodgelab.report.tables` — results -> rows, summaries, Table III/IV layouts (pure).
* :mod:`dodgelab.report.figures` — PNG figures (matplotlib Agg, deterministic).
* :mod:`dodgelab.report.html` — the document model, Markdown and self-contained HTML.
* :mod:`dodgelab.report.ablation` — ``build_report`` (files from results) and
  ``run_ablation`` (replay what is missing, then report).
* :mod:`dodgelab.report.cli` — the ``report ablation`` and ``sweep`` Typer commands.
"""
