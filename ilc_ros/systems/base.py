"""What a system is: the descriptor every system folder exports (ROS-free).

A system (``ilc_ros/systems/<name>/``) holds everything that belongs to one paper's experiment:
its core (models, laws, memory format), its parameter tables (the one source of every setting),
its nodes, its batch run and its analysis. Its ``__init__.py`` exports ``SYSTEM``, a
:class:`SystemSpec` that the shared code reads: the experiment and sweep commands, the recorder
(which topics to record, with which type and QoS, and whose settings), ``setup.py`` (which
executables to install), the tests (which YAML to compare with which table, which modules must
be ROS-free).

Names in a spec are strings (``'module:attr'``, message type names, QoS profile names), so
reading the registry imports neither rclpy nor the system's nodes.
"""

from dataclasses import dataclass, field
import importlib

from ilc_ros.core.errors import IlcConfigError
from ilc_ros.core.params import check_value, cross_check_of, spec_table, table_defaults


def load(target):
    """Import ``'package.module:attr'`` (or ``'package.module'``) and return the object."""
    module, _, attr = target.partition(':')
    obj = importlib.import_module(module)
    return getattr(obj, attr) if attr else obj


@dataclass(frozen=True)
class TopicSpec:
    """One topic of a system.

    Attributes
    ----------
    name : str
        Topic name, relative (resolved in the node's namespace) unless it starts with ``/``
        (only ``/clock``, which rclpy's time source listens to).
    msgtype : str
        Message type, ``pkg/msg/Type``.
    qos : str
        Name of a profile in :data:`ilc_ros.ros.qos.PROFILES`.
    publisher : str
        Role of the node that publishes it (``plant``, ``controller``, ...).
    description : str
        What it carries, with units.
    optional : bool
        Published only when a parameter enables it; recorded once it carries a message (a bag
        has no empty channel for it).
    """

    name: str
    msgtype: str
    qos: str
    publisher: str
    description: str
    optional: bool = False


@dataclass(frozen=True)
class NodeSpec:
    """One node of a system.

    Attributes
    ----------
    role : str
        ``plant``, ``controller`` or another role name (``features``).
    executable : str
        Console script and node name (system-prefixed, e.g. ``kuc1991_plant``).
    entry : str
        ``'module:function'`` of its ``main``.
    params : str
        ``'module:attr'`` of its parameter table (a :class:`~ilc_ros.core.params.ParamTable`,
        or a plain tuple of ParamSpec when no check across rows is needed).
    in_experiment : bool
        Whether ``ilc_experiment`` starts it.
    description : str
        One line for ``--help`` texts and the README.
    """

    role: str
    executable: str
    entry: str
    params: str
    in_experiment: bool = True
    description: str = ''

    @property
    def table(self):
        """Return the parameter table: a tuple of :class:`~ilc_ros.core.params.ParamSpec`."""
        return load(self.params)


@dataclass(frozen=True)
class SystemSpec:
    """The descriptor of one system (see the module docstring).

    Attributes
    ----------
    name : str
        Registry name (``kuc1991``); also the config file stem and the bag tag.
    title : str
        One line: paper and plant.
    nodes : tuple of NodeSpec
        Its nodes; the experiment starts those with ``in_experiment``.
    topics : tuple of TopicSpec
        Every topic its nodes publish, plus ``/clock``; the recorder records exactly these.
    sample_topic, command_topic : str
        The per-sample topics: the plant's output and the controller's answer (the experiment
        drains them before closing the bag).
    batch : str
        ``'module:function'`` of ``run(settings, iterations, progress=None) -> list of dict``,
        the in-process run of the same core objects (per-iteration figures).
    batch_many : str or None
        ``'module:function'`` of ``run_many(settings_list, iterations) -> list of lists``: several
        configurations run at once, each result equal to what ``batch`` gives for it (the
        sweep uses it; None: the system runs one configuration at a time).
    analysis : str
        Module with ``load(bag, allow_truncated=False)``, ``table(data)``, ``claims(data)``,
        ``format_claims(claims)``, ``figure(data, path)`` and ``write_csv(data, path)``.
    cli : str
        Module with ``add_arguments(parser)`` (the system's own experiment options),
        ``overrides(args) -> {role: {param: value}}`` and ``progress_text(values) -> str``.
    extra_tools : dict
        Further console scripts of the system: ``{executable: 'module:function'}``.
    ros_batch_rtol : float
        How closely a lockstep run over ROS reproduces the batch run's figures (relative): the
        messages' precision (float64 everywhere: rounding only; float32 fields: more).
    """

    name: str
    title: str
    nodes: tuple
    topics: tuple
    sample_topic: str
    command_topic: str
    batch: str
    analysis: str
    cli: str
    batch_many: str = None
    extra_tools: dict = field(default_factory=dict)
    ros_batch_rtol: float = 1e-9

    @property
    def config_file(self):
        """Name of its parameter file in ``config/``."""
        return f'{self.name}.yaml'

    def node(self, role):
        """Return the :class:`NodeSpec` of ``role``."""
        for spec in self.nodes:
            if spec.role == role:
                return spec
        raise KeyError(f'system {self.name} has no {role} node')

    @property
    def experiment_nodes(self):
        """Return the nodes ``ilc_experiment`` starts, in start order (controller before plant)."""
        order = {'controller': 0, 'plant': 2}
        return tuple(sorted((n for n in self.nodes if n.in_experiment),
                            key=lambda n: order.get(n.role, 1)))

    def topic(self, name):
        """Return the :class:`TopicSpec` named ``name``."""
        for spec in self.topics:
            if spec.name == name:
                return spec
        raise KeyError(f'system {self.name} has no topic {name}')

    def defaults(self):
        """Return ``{executable: {param: default}}`` of every node (the paper's settings)."""
        return {n.executable: table_defaults(n.table) for n in self.nodes}

    def settings(self, overrides=None):
        """Defaults with ``overrides`` (``{role or executable: {param: value}}``) applied.

        Every overridden value is checked against its row, and each overridden node's values
        against its table's check across rows (:class:`~ilc_ros.core.params.ParamTable`), the
        checks the node runs (IlcConfigError naming the node and the parameter), so a batch run
        accepts exactly what the node would.
        """
        out = self.defaults()
        touched = []
        for who, values in (overrides or {}).items():
            node = self._node_named(who)
            table = spec_table(node.table)
            for name, value in values.items():
                if name not in table:
                    raise IlcConfigError(f'{node.executable} has no parameter {name!r}; known: '
                                         f'{sorted(table)}')
                reason = check_value(table[name], value)
                if reason:
                    raise IlcConfigError(f'{node.executable}: {reason}')
                out[node.executable][name] = value
            if node not in touched:
                touched.append(node)
        for node in touched:
            cross = cross_check_of(node.table)
            reason = cross(out[node.executable]) if cross is not None else None
            if reason:
                raise IlcConfigError(f'{node.executable}: {reason}')
        return out

    def _node_named(self, who):
        for node in self.nodes:
            if who in (node.role, node.executable):
                return node
        raise IlcConfigError(f'system {self.name} has no node {who!r}; its nodes: '
                             f'{[n.executable for n in self.nodes]}')
