"""The start and the configure step every managed controller shares.

:func:`start` configures and activates an unmanaged node at construction (``ros2 run``), or
leaves a managed one unconfigured for ``ros2 lifecycle``; :func:`configure` runs a node's
configure step recording what it creates (:class:`CreatedEntities`), so that a failed
configure, and later cleanup, destroy exactly that.
"""

from rclpy.lifecycle import TransitionCallbackReturn

from ilc_ros.core.errors import IlcError


def start(node):
    """Unmanaged: configure and activate now (raising configure's error); managed: wait.

    Through the lifecycle either way, so that ``ros2 lifecycle get`` shows the truth; a user's
    mistake ends an unmanaged start-up with one line (the caller's ``run`` prints it).
    """
    if node.params['managed']:
        node.get_logger().info(
            'managed: unconfigured; configure and activate it with ros2 lifecycle set '
            f'{node.get_fully_qualified_name()} configure (then activate)')
        return
    if node.trigger_configure() != TransitionCallbackReturn.SUCCESS:
        raise node._configure_error or IlcError('configure failed')
    node.trigger_activate()


def configure(node, step, undo):
    """Run ``step()`` as the lifecycle's configure; on an error destroy what it made, ``undo()``.

    What ``step`` creates is kept in ``node._made`` (for cleanup); its error in
    ``node._configure_error`` (raised again by an unmanaged :func:`start`, logged when managed).
    """
    node._made = CreatedEntities(node)
    try:
        with node._made:
            step()
    except Exception as exc:  # noqa: B902 -- undone, then raised again by an unmanaged start
        node._configure_error = exc
        if isinstance(exc, IlcError) and node.params['managed']:
            node.get_logger().error(f'configure failed: {exc}')
        node._made.destroy()
        undo()
        return TransitionCallbackReturn.FAILURE
    return TransitionCallbackReturn.SUCCESS


class CreatedEntities:
    """The publishers, subscriptions, timers, services and clients made inside a ``with``.

    Usage: ``with CreatedEntities(node) as made: ...create...``; then ``made.destroy()``.
    """

    KINDS = ('timers', 'subscriptions', 'services', 'clients', 'publishers')

    def __init__(self, node):
        self.node = node
        self._before = None
        self.made = {kind: [] for kind in self.KINDS}

    def _now(self):
        return {kind: set(getattr(self.node, kind)) for kind in self.KINDS}

    def __enter__(self):
        self._before = self._now()
        return self

    def __exit__(self, *exc):
        now = self._now()
        for kind in self.KINDS:
            self.made[kind] += [e for e in now[kind] if e not in self._before[kind]]
        return False

    def destroy(self):
        """Destroy what was made (timers first, publishers last); idempotent."""
        node = self.node
        for timer in self.made['timers']:
            timer.cancel()
            node.destroy_timer(timer)
        for sub in self.made['subscriptions']:
            node.destroy_subscription(sub)
        for srv in self.made['services']:
            node.destroy_service(srv)
        for cli in self.made['clients']:
            node.destroy_client(cli)
        for pub in self.made['publishers']:
            node.destroy_publisher(pub)
        self.made = {kind: [] for kind in self.KINDS}
