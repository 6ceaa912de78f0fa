"""The paper's experiments (Analysis, Experiments 1-5, Tables I-VIII) as one command each.

``activehof experiment NAME --out DIR`` (docs/experiments.md). Each module holds one experiment:
a config dataclass with the paper's settings (``default_config(quick)``), module-level unit
functions run by :mod:`activehof.experiments.runner` (cached, resumable, process pool or Ray),
and ``run(ctx, cfg) -> results``, which writes CSV + JSON, tables beside the paper's
(:mod:`activehof.experiments.tables`) and figures into ``ctx.out``. :mod:`report` gathers them.
"""

EXPERIMENTS = {
    "entropy": "activehof.experiments.entropy",
    "coverage": "activehof.experiments.coverage",
    "multiview": "activehof.experiments.multiview",
    "novel-class": "activehof.experiments.novel_class",
    "robot": "activehof.experiments.robot",
    "stopping": "activehof.experiments.stopping",
}
"""Experiment name (the CLI's NAME) -> module."""
