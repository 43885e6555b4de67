"""
SIGINT and SIGTERM as a request to stop (the node's spin loop asks ``requested``).

Only the standard library: quat_tools.node_main installs it before anything heavy is
imported. A second signal while stopping raises KeyboardInterrupt.
"""

import signal


class StopRequest:
    """SIGINT and SIGTERM, taken as a request to stop (``requested``); see the module."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self):
        self.signum = None

    @classmethod
    def install(cls):
        """Return a StopRequest that now handles SIGINT and SIGTERM."""
        stop = cls()
        for signum in cls.SIGNALS:
            signal.signal(signum, stop._on_signal)
        return stop

    def requested(self):
        """Return whether a signal asked to stop."""
        return self.signum is not None

    def _on_signal(self, signum, frame):
        if self.signum is not None:           # a second one: stop whatever runs now
            raise KeyboardInterrupt()
        self.signum = signum
