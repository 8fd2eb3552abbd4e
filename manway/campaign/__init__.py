"""The evaluation campaign: the whole task over many randomised scenes, with faults.

Not part of the service: it drives the console (:class:`server.task.console.Console`)
headless, and only the ``manway`` command imports it.

| module | job |
|---|---|
| :mod:`manway.campaign.trials` | one trial on one seed, scored against the twin's truth |
| :mod:`manway.campaign.run` | many trials in worker processes or on Ray |
| :mod:`manway.campaign.faults` | the faults injected into trials, and how a faulted trial ended |
| :mod:`manway.campaign.summary` | Table 4 and the rest of a campaign's JSON |
| :mod:`manway.campaign.evaluate` | ``manway evaluate``: campaigns, the run-log records, the report |
| :mod:`manway.campaign.report` | the Markdown report and its plots |
"""
