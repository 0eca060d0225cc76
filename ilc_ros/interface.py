"""The trial protocol every system shares: topic names, status names, value encoding (ROS-free).

Topics (relative names, resolved in the nodes' namespace; ``/clock`` is absolute because
rclpy's time source listens there):

``ilc/reference`` (trajectory_msgs/JointTrajectory)
    Published by the plant at every trial start, stamped with the trial start.
``ilc/trial_status`` (diagnostic_msgs/DiagnosticArray)
    The plant's verdicts: a status named ``<plant node>/trial`` at every trial end (level OK:
    complete; ERROR: aborted, with the reason) and ``<plant node>/run`` when the run ends.
``ilc/metrics`` (diagnostic_msgs/DiagnosticArray)
    The controller's ``<controller node>/iteration`` figures after every learned trial,
    ``<controller node>/stop`` when it stopped commanding a trial (the reason, the sample, the
    time), and system-specific reports (``<controller node>/convergence``).
``ilc/controller_state`` (lifecycle_msgs/State, latched)
    The controller's lifecycle state, published at start-up and at every transition. A plant
    starts a trial only while the controller that publishes it is ``active`` (it waits
    otherwise) and aborts the running trial when it stops being active; a plant whose
    controller publishes no state (one that knows nothing of it) runs its trials as before.
``ilc/metrics_values`` (std_msgs/Float64MultiArray)
    The same per-iteration figures as plain numbers, for plotting tools (Foxglove, PlotJuggler):
    ``layout.dim[i].label`` names ``data[i]`` (see :func:`flatten`).

Every ``KeyValue.value`` of these statuses is JSON (numbers, strings, lists): read it with
:func:`decode_value` (or any JSON parser). Keys are documented in the README per system. The
``hardware_id`` of every status is the system's name; the nodes, the recorder and the analysis
ignore statuses of other systems.
"""

import json
import math

import numpy as np

CLOCK = '/clock'
REFERENCE = 'ilc/reference'
TRIAL_STATUS = 'ilc/trial_status'
METRICS = 'ilc/metrics'
METRICS_VALUES = 'ilc/metrics_values'
CONTROLLER_STATE = 'ilc/controller_state'

TRIAL = 'trial'              # plant: one trial ended
RUN = 'run'                  # plant: the run ended (all trials, or stopped)
ITERATION = 'iteration'      # controller: figures of one learned iteration
CONVERGENCE = 'convergence'  # controller: a convergence-condition report
STOP = 'stop'                # controller: it stopped commanding a trial (not learned from)
PARAMETERS = 'parameters'    # controller: parameters applied from a trial on (set between)


def status_name(node_name, kind):
    """Return the DiagnosticStatus name of a report ``kind`` by ``node_name``."""
    return f'{node_name}/{kind}'


def status_kind(name):
    """Return the report kind of a status name (``'kuc1991_plant/trial'`` -> ``'trial'``)."""
    return str(name).rsplit('/', 1)[-1]


def _plain(value):
    if isinstance(value, np.ndarray):
        return [_plain(v) for v in value.tolist()]
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (np.floating, float)):
        value = float(value)
        return value if math.isfinite(value) else None
    if isinstance(value, np.bool_):
        return bool(value)
    return value


def encode_value(value):
    """JSON text of a value (arrays become lists; NaN and Inf become null)."""
    return json.dumps(_plain(value), separators=(',', ':'))


def decode_value(text):
    """Parse a value written by :func:`encode_value`; text that is not JSON stays a string."""
    try:
        return json.loads(text)
    except (TypeError, ValueError):
        return str(text)


def flatten(values, prefix=''):
    """``[(label, float)]`` of every number in ``values`` (lists get ``.i`` suffixes, 1-based).

    Booleans become 0/1; strings and None are skipped. Used for ``ilc/metrics_values``.
    """
    out = []
    for key, value in values.items():
        label = f'{prefix}{key}'
        value = _plain(value)
        if isinstance(value, bool):
            out.append((label, float(value)))
        elif isinstance(value, (int, float)):
            out.append((label, float(value)))
        elif isinstance(value, list):
            flat = np.asarray(value, dtype=object).reshape(-1) if value else []
            for i, v in enumerate(flat, start=1):
                if isinstance(v, (bool, int, float)) and v is not None:
                    out.append((f'{label}.{i}', float(v)))
        elif isinstance(value, dict):
            out.extend(flatten(value, prefix=f'{label}.'))
    return out
