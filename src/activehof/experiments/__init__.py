"""The paper's experiments (Analysis, Experiments 1-5, Tables I-IX) as one command each.

``activehof experiment NAME --out DIR`` (docs/experiments.md). Each module holds one experiment:
a config dataclass with the paper's settings (``default_config(quick)``; its
:func:`~activehof.configs.option` fields are the command's options), typed unit params and
results with module-level unit functions run by :mod:`activehof.experiments.runner` (cached,
resumable, process pool or Ray), and ``run(ctx, cfg) -> results``, which writes CSV + JSON,
tables beside the paper's (:mod:`activehof.experiments.tables`) and figures into ``ctx.out``.
:mod:`activehof.experiments.registry` names them (``EXPERIMENTS``); :mod:`report` gathers them.
"""
