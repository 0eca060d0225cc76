"""What every command-line tool shares: the common options, the environment, errors, progress.

The options every tool shares are declared here once (argparse parent parsers) and mean the
same everywhere. Every tool ends a user's mistake or a failed run with one line on stderr and
exit code 2 (:class:`UsageError`), never a traceback.
"""

import argparse
import os
import random
import sys

from ilc_ros import systems


class UsageError(Exception):
    """A user's mistake or a failed run: printed as one line, exit code 2."""


def run_options():
    """Options of the tools that run a system: ``--iterations``, ``--params``, ... ."""
    p = argparse.ArgumentParser(add_help=False)
    g = p.add_argument_group('run options (every system)')
    g.add_argument('--iterations', type=int, metavar='N',
                   help="number of trials (default: the parameter file's n_trials)")
    g.add_argument('--params', metavar='YAML',
                   help='parameter file (default: config/<system>.yaml, else the installed copy)')
    g.add_argument('--mode', choices=('lockstep', 'realtime'),
                   help='lockstep (default): the plant waits for each command; realtime: it '
                   'steps on a wall timer')
    g.add_argument('--no-learning', action='store_true', help='feedback only, nothing learned')
    g.add_argument('--set', action='append', default=[], metavar='NODE.PARAM=VALUE',
                   help='override any parameter, e.g. --set controller.beta=[0.5,0.5,0.5] '
                   '(NODE: plant, controller or an executable name; VALUE in YAML syntax)')
    return p


def output_options():
    """Options of the tools that write results: ``--bag``, ``--no-figure``, ``--no-progress``."""
    p = argparse.ArgumentParser(add_help=False)
    g = p.add_argument_group('output options (every system)')
    g.add_argument('--bag', metavar='DIR', help='bag folder to create (default: '
                   'bags/<date>-<time>_<system>)')
    g.add_argument('--no-figure', action='store_true', help='do not draw the figure')
    g.add_argument('--no-progress', action='store_true', help='no progress bar')
    return p


def ros_options():
    """Options of the tools that start ROS nodes: ``--domain-id``, ``--namespace``."""
    p = argparse.ArgumentParser(add_help=False)
    g = p.add_argument_group('ROS options (every system)')
    g.add_argument('--domain-id', type=int, metavar='ID',
                   help='ROS_DOMAIN_ID 0..101 (default: $ROS_DOMAIN_ID, else a random 1..101)')
    g.add_argument('--namespace', metavar='NS',
                   help='run every node (and the recorder) in this namespace, e.g. robot1')
    return p


def bag_options():
    """Options of the tools that read a bag: ``--allow-truncated``."""
    p = argparse.ArgumentParser(add_help=False)
    p.add_argument('--allow-truncated', action='store_true',
                   help='read a bag whose recorder was killed, up to its last complete chunk')
    return p


def split_system(argv):
    """Return ``(system name, remaining argv)``: the first argument if it names a system."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and not argv[0].startswith('-'):
        if argv[0] not in systems.names():
            raise UsageError(f'unknown system {argv[0]!r}; known: {", ".join(systems.names())}')
        return argv[0], argv[1:]
    return systems.DEFAULT, argv


def parse_set(items):
    """``--set NODE.PARAM=VALUE`` items -> ``{node: {param: value}}`` (values parsed as YAML).

    Only the syntax is checked here; :func:`set_by_executable` checks the names.
    """
    import yaml
    out = {}
    for item in items:
        key, sep, text = item.partition('=')
        node, dot, param = key.partition('.')
        if not sep or not dot or not node or not param:
            raise UsageError(f'--set {item!r}: expected NODE.PARAM=VALUE, e.g. '
                             'controller.beta=[0.5,0.5,0.5]')
        try:
            value = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise UsageError(f'--set {item!r}: the value is not YAML: {exc}') from None
        out.setdefault(node, {})[param] = value
    return out


def set_by_executable(system, overrides, what='--set'):
    """``{role or executable: {param: value}}`` -> ``{executable: ...}``, every name checked.

    UsageError naming an unknown node or parameter and the closest known one.
    """
    out = {}
    for who, values in overrides.items():
        node = next((n for n in system.nodes if who in (n.role, n.executable)), None)
        if node is None:
            names = [n.role for n in system.nodes] + [n.executable for n in system.nodes]
            raise UsageError(f'{what}: system {system.name} has no node {who!r} (closest '
                             f'known: {closest(who, names)!r}); its nodes: '
                             f'{", ".join(n.role for n in system.nodes)}')
        table = {s.name for s in node.table}
        for name in values:
            if name not in table:
                raise UsageError(f'{what} {who}.{name}: {node.executable} has no parameter '
                                 f'{name!r} (closest known: {closest(name, table)!r})')
        out.setdefault(node.executable, {}).update(values)
    return out


def find_params_file(name, system=None):
    """``config/<name>`` in the working directory, else the installed share/ilc_ros copy.

    With ``system`` (a SystemSpec) and no such file, the file is generated from the system's
    tables into a fresh temporary folder (a new system needs no config file of its own).
    """
    local = os.path.join('config', name)
    if os.path.exists(local):
        return local
    share = os.path.join(sys.prefix, 'share', 'ilc_ros', 'config', name)
    if os.path.exists(share):
        return share
    if system is not None:
        import tempfile
        path = os.path.join(tempfile.mkdtemp(prefix=f'ilc_ros-{system.name}-'), name)
        with open(path, 'w', encoding='utf-8') as f:
            f.write(system.config_text())
        return path
    raise UsageError(f'parameter file {name} not found in ./config or {share}')


#: Parameters every rclpy node declares (or accepts) besides its table's, as ``ros2 param dump``
#: writes them: accepted in any section and passed on, never part of a system's settings.
ROS_PARAMS = ('use_sim_time', 'start_type_description_service')


def is_ros_param(name):
    """Whether ``name`` is rclpy's own (``use_sim_time``, ``qos_overrides.*``, ...)."""
    return name in ROS_PARAMS or name.startswith('qos_overrides.')


def closest(name, known):
    """Return the known name closest to ``name`` (difflib), for "did you mean" hints."""
    import difflib
    known = sorted(known)
    match = difflib.get_close_matches(name, known, n=1, cutoff=0.0)
    return match[0] if match else None


def unknown_text(what, name, known):
    """``unknown parameter 'betta' (closest known: 'beta')``: the one line for a wrong name."""
    near = closest(name, known)
    return f'unknown {what} {name!r}' + (f' (closest known: {near!r})' if near else '')


def _flatten(params, prefix=''):
    """Nested mappings -> dotted names, as rcl reads them (``ros2 param dump`` nests on '.')."""
    out = {}
    for key, value in params.items():
        name = f'{prefix}{key}'
        if isinstance(value, dict):
            out.update(_flatten(value, name + '.'))
        else:
            out[name] = value
    return out


def read_params_file(path):
    """Read a ROS parameter YAML: ``[(section key, {param: value})]`` in file order.

    Any key form: ``/**``, ``/**/node``, ``/ns/node`` (a ``ros2 param dump``), or a bare node
    name, which the tools read as that node in any namespace (``/**/node``: rcl alone would
    apply it only outside a namespace). Nested parameter mappings are flattened to dotted
    names, as rcl reads them.
    UsageError if the file is unreadable or not a parameter file.
    """
    import yaml
    try:
        with open(path, encoding='utf-8') as f:
            doc = yaml.safe_load(f) or {}
    except OSError as exc:
        raise UsageError(f'cannot read parameter file {path}: {exc.strerror}') from None
    except yaml.YAMLError as exc:
        raise UsageError(f'parameter file {path} is not YAML: {exc}') from None
    if not isinstance(doc, dict):
        raise UsageError(f'parameter file {path}: expected a mapping of node names')
    out = []
    for node, body in doc.items():
        params = body.get('ros__parameters') if isinstance(body, dict) else None
        if not isinstance(params, dict):
            raise UsageError(f'parameter file {path}: {node} has no ros__parameters mapping')
        key = str(node)
        out.append((key if key.startswith('/') else f'/**/{key}', _flatten(params)))
    return out


def key_matches(key, fqn):
    """Whether the section key ``key`` applies to the node ``fqn`` (rcl's wildcards).

    ``/**`` stands for any number of namespace tokens (none included), ``/*`` for one.
    """
    import re
    pattern = ''
    for token in key.strip('/').split('/'):
        pattern += '(/[^/]+)*' if token == '**' else '/[^/]+' if token == '*' else \
            '/' + re.escape(token)
    return re.fullmatch(pattern, fqn) is not None


def node_fqn(name, namespace=None):
    """``/ns/name`` (``/name`` without a namespace)."""
    ns = (namespace or '').strip('/')
    return f'/{ns}/{name}' if ns else f'/{name}'


def node_params(system, sections, namespace=None, path='the parameter file'):
    """Return what each node of ``system`` gets from a parameter file, as rcl resolves it.

    Parameters
    ----------
    system : SystemSpec
        The system whose nodes (and ``trial_recorder``) the sections are for.
    sections : list of (str, dict)
        :func:`read_params_file`'s sections.
    namespace : str, optional
        Namespace the nodes run in (the keys must match it, as rcl matches them).
    path : str
        The file's name, for the messages.

    Returns
    -------
    dict
        ``{executable: {param: value}}`` for every node of the system and ``trial_recorder``
        (later sections override earlier ones, as in rcl); rclpy's own parameters
        (:func:`is_ros_param`) included.

    Raises
    ------
    UsageError
        A section naming no node of the system, one keyed for another namespace, or a
        parameter no node (of that section) declares: the one line names it and the closest
        known name.
    """
    from ilc_ros.core.params import RECORDER_PARAMS
    tables = {n.executable: {s.name for s in n.table} for n in system.nodes}
    tables['trial_recorder'] = {s.name for s in RECORDER_PARAMS}
    every = set().union(*tables.values())
    out = {exe: {} for exe in tables}
    for key, params in sections:
        last = key.rstrip('/').rsplit('/', 1)[-1]
        if last in ('**', '*'):
            targets = [exe for exe in tables if key_matches(key, node_fqn(exe, namespace))]
            for name in params:
                if not is_ros_param(name) and name not in every:
                    raise UsageError(f'{path}: section {key}: ' + unknown_text(
                        'parameter', name, every) + f' (no node of {system.name} declares it)')
        else:
            if last not in tables:
                raise UsageError(f'{path}: ' + unknown_text('node section', last, tables)
                                 + f'; the nodes of {system.name}: {", ".join(tables)}')
            fqn = node_fqn(last, namespace)
            if not key_matches(key, fqn):
                ns = '/' + (namespace or '').strip('/')
                raise UsageError(f'{path}: section {key} does not apply to {fqn} (the '
                                 f'namespace of this run: {ns}); key it /**/{last} to apply in '
                                 'any namespace')
            targets = [last]
            for name in params:
                if not is_ros_param(name) and name not in tables[last]:
                    raise UsageError(f'{path}: {last}: ' + unknown_text('parameter', name,
                                                                        tables[last]))
        for exe in targets:
            out[exe].update({k: v for k, v in params.items()
                             if is_ros_param(k) or k in tables[exe]})
    return out


def table_params(values):
    """``values`` without rclpy's own parameters: what a system's settings take."""
    return {k: v for k, v in values.items() if not is_ros_param(k)}


def params_yaml(per_node, namespace=None):
    """Return a parameter YAML giving each node exactly ``per_node[executable]`` (FQN keys)."""
    import yaml
    doc = {node_fqn(exe, namespace): {'ros__parameters': dict(values)}
           for exe, values in per_node.items() if values}
    return yaml.safe_dump(doc, default_flow_style=None, sort_keys=False)


def choose_domain_id(requested=None):
    """Return ``requested``, else $ROS_DOMAIN_ID, else a random id in 1..101 (not 0)."""
    if requested is not None:
        if not 0 <= requested <= 101:
            raise UsageError(f'--domain-id must be in 0..101; got {requested}')
        return requested
    env_domain = os.environ.get('ROS_DOMAIN_ID')
    if env_domain:
        try:
            value = int(env_domain)
        except ValueError:
            raise UsageError(f'ROS_DOMAIN_ID must be an integer; got {env_domain!r}') from None
        return value
    return random.randint(1, 101)


def ros_environment(domain_id=None, env=None):
    """Environment for ROS processes the package starts (and for its own rclpy context).

    Sets ``ROS_DOMAIN_ID`` when given, keeps DDS discovery on loopback
    (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``) unless the user set it, and points
    ``AMENT_PREFIX_PATH`` at this environment's prefix when it is unset.
    """
    env = dict(os.environ if env is None else env)
    if domain_id is not None:
        env['ROS_DOMAIN_ID'] = str(domain_id)
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    env.setdefault('AMENT_PREFIX_PATH', sys.prefix)
    env['PYTHONUNBUFFERED'] = '1'
    return env


class Progress:
    """tqdm bar over trials; the postfix shows the last iteration's figures."""

    def __init__(self, total, text=None, enabled=True):
        self.total = total
        self.text = text or (lambda values: f'it {values.get("iteration")}')
        self.bar = None
        if enabled:
            from tqdm import tqdm
            self.bar = tqdm(total=total or None, unit='trial', dynamic_ncols=True,
                            bar_format='{l_bar}{bar}| {n_fmt}/{total_fmt} [{elapsed}<{remaining}]'
                            ' {postfix}')
        self.trials = 0
        self.aborted = 0
        self.last = None

    def on_status(self, values, level):
        """Count a trial that ended (level 0: complete)."""
        self.trials += 1
        if level != 0:
            self.aborted += 1
        if self.bar is not None:
            self.bar.update(1)
            self._postfix()

    def on_metrics(self, values):
        """Show the figures of an iteration."""
        self.last = values
        self._postfix()

    def _postfix(self):
        if self.bar is None or self.last is None:
            return
        try:
            text = self.text(self.last)
        except (KeyError, TypeError, ValueError):
            text = f'it {self.last.get("iteration")}'
        self.bar.set_postfix_str(text + (f', {self.aborted} aborted' if self.aborted else ''))

    def close(self):
        """Close the bar."""
        if self.bar is not None:
            self.bar.close()


def main_wrapper(prog, func, argv):
    """Run ``func(argv)``; a UsageError (or a package error) prints one line and returns 2."""
    from ilc_ros.core.errors import IlcError
    try:
        return func(argv)
    except (UsageError, IlcError) as exc:
        print(f'{prog}: error: {exc}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f'{prog}: interrupted', file=sys.stderr)
        return 130
