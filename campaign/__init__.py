"""The evaluation campaign: the whole task over many randomised scenes, with faults.

Not part of the service: it drives the console (:class:`server.task.console.Console`)
headless, and only the ``manway`` command imports it.

| module | job |
|---|---|
| :mod:`campaign.trials` | one trial on one seed, scored against the twin's truth |
| :mod:`campaign.run` | many trials in worker processes or on Ray |
| :mod:`campaign.faults` | the faults injected into trials, and how a faulted trial ended |
| :mod:`campaign.summary` | Table 4 and the rest of a campaign's JSON |
| :mod:`campaign.evaluate` | ``manway evaluate``: campaigns, the run-log records, the report |
| :mod:`campaign.report` | the Markdown report and its plots |
"""
