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
    """``--set NODE.PARAM=VALUE`` items -> ``{node: {param: value}}`` (values parsed as YAML)."""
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


def read_params_file(path):
    """Read a ROS parameter YAML: ``{node name: {param: value}}`` (UsageError if unusable)."""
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
    out = {}
    for node, body in doc.items():
        params = body.get('ros__parameters') if isinstance(body, dict) else None
        if not isinstance(params, dict):
            raise UsageError(f'parameter file {path}: {node} has no ros__parameters mapping')
        out[str(node).lstrip('/')] = params
    return out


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
