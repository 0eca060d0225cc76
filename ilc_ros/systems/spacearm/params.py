"""Parameter tables of the space manipulator: the one source of every setting.

The rows are written in :mod:`ilc_ros.systems.spacearm.core.settings`, their defaults read from
the core (the example system, the experiment, the gain constants); the controller's table
checks the per-joint lengths against ``n_links`` (:func:`per_joint_lengths`). The nodes declare
these tables, :func:`ilc_ros.systems.spacearm.core.batch.run` starts from them, and
``config/spacearm.yaml`` is generated from them (``scripts/make_config.py spacearm``).
"""

from ilc_ros.systems.spacearm.core.settings import (CONTROLLER_PARAMS, per_joint_lengths,
                                                    PLANT_PARAMS)

__all__ = ['CONTROLLER_PARAMS', 'per_joint_lengths', 'PLANT_PARAMS']
