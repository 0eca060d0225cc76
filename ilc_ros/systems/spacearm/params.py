"""Parameter tables of the space manipulator: the one source of every setting.

The rows are written in :mod:`ilc_ros.systems.spacearm.core.settings`, their defaults read from
the core (the example system, the experiment, the gain constants). The nodes declare these
tables, :func:`ilc_ros.systems.spacearm.core.batch.run` starts from them, and
``config/spacearm.yaml`` is generated from them (``scripts/make_config.py spacearm``).
"""

from ilc_ros.systems.spacearm.core.settings import CONTROLLER_PARAMS, PLANT_PARAMS, validate

__all__ = ['CONTROLLER_PARAMS', 'PLANT_PARAMS', 'validate']
