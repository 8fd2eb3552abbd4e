"""Manway: the open digital-twin operator console for robotic maintenance in confined
workspaces (nozzle dam replacement in a PWR steam generator).

One import package. Its parts keep their folders in the repository (``twin/``,
``perception/``, ``planning/``, ``server/``, ``static/``), mapped by ``pyproject.toml``:

| package | what |
|---|---|
| :mod:`manway.twin` | the MuJoCo digital twin, its collision checker, camera and faults |
| :mod:`manway.perception` | the compartment's 6D pose: DOPE-style network, ICP, gates |
| :mod:`manway.planning` | IRM base placement, navigation, the learned passage, OMPL baselines |
| :mod:`manway.server` | the FastAPI console, the task state machine, the 3D view |
| :mod:`manway.static` | the operator's page |
| :mod:`manway.campaign` | ``manway evaluate``: trials, faults, Table 4 |
| :mod:`manway.bench` | ``manway bench ...`` |
| :mod:`manway.cli` | the ``manway`` command |
"""

from importlib import metadata

try:
    __version__ = metadata.version("manway")
except metadata.PackageNotFoundError:  # a checkout that was never installed
    __version__ = "0+unknown"
