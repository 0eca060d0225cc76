"""Service calls that survive a lost reply.

A request sent the moment a service is discovered can lose its answer: the server's reply
writer has not matched the client's reader yet, so the reply goes nowhere and the future never
completes (seen on CI: a recorder never got a controller's parameters). :class:`AskAgain`
gives such a call up after ``timeout`` seconds and makes it again.
"""

import time


class AskAgain:
    """One outstanding call of ``client``, made again when unanswered for ``timeout`` s.

    ``poll(make_request, on_done)`` from a timer: it sends when nothing is outstanding and the
    service is ready, and gives up a call that waited too long (the next ``poll`` sends again).
    ``on_done(future)`` runs for the answered call only.
    """

    def __init__(self, client, timeout=1.0, clock=None):
        self.client, self.timeout = client, float(timeout)
        self.clock = clock or (lambda: time.monotonic())
        self.future, self.asked = None, None
        self.retries = 0

    @property
    def busy(self):
        """Whether a call is outstanding."""
        return self.future is not None

    def poll(self, make_request, on_done):
        """Send, or give up a call unanswered for ``timeout``; returns whether one is out."""
        now = self.clock()
        if self.future is not None and now - self.asked > self.timeout:
            self.client.remove_pending_request(self.future)
            self.future = None
            self.retries += 1
        if self.future is None and self.client.service_is_ready():
            future = self.client.call_async(make_request())
            self.future, self.asked = future, now
            future.add_done_callback(lambda f: self._done(f, on_done))
        return self.future is not None

    def _done(self, future, on_done):
        if future is not self.future:
            return                     # a call given up earlier that was answered after all
        self.future = None
        on_done(future)
