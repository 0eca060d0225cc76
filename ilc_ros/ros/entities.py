"""What a lifecycle node's configure created, so that cleanup destroys exactly that."""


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
