"""The Monte-Carlo campaigns of ``windcli campaign`` (:mod:`windcli.campaign`), one module
each: :mod:`~windcli.campaigns.quad` (paper 001 Tables VI-VIII),
:mod:`~windcli.campaigns.fixedwing` (paper 000 Table 3) and :mod:`~windcli.campaigns.helix`
(paper 002 Fig. 3).

Each defines ``SCENARIO``, ``CHOICES`` (the filters it can run) and ``DEFAULT_FILTERS``,
``DEFAULT_N``, ``DEFAULT_DURATION``, ``OPTIONS`` (its own settings), ``ERRORS_KIND`` (the
sensor-error profile kind) and ``execute(seeds, filters, sensor_errors, duration, engine,
progress, **options) -> windcli.campaign.Outcome``; beside it ``campaign()`` (the raw
per-run results), ``summarise()`` and the formatting of the paper's table.
"""
