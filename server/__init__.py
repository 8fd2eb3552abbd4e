"""The console service, by capability (each layer imports only the ones below it):

- :mod:`server.api`: HTTP and WebSocket: the app (``main.py``), one router per resource
  (``routes/``), request and response models, the error table, security, idempotency,
  telemetry;
- :mod:`server.view`: the live 3D view (viser) and its feed from the console;
- :mod:`server.task`: the console's domain: the ``Console`` facade, the state machine, one
  module per phase, verified motion, the simulation loop, watchdogs, Table 4;
- ``settings.py``, ``runlog.py``: deployment settings (``MANWAY_*``) and the SQLite run
  log, used by all of them.

Below: ``planning/``, ``perception/``, ``twin/``. The evaluation campaign (``campaign/``)
drives the console from outside and is not imported by it.
"""
