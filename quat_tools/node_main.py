"""
The attitude_node console script: Ctrl-C and SIGTERM are a request to stop, from line one.

Only the standard library here: the handlers are set before rclpy, numpy and the node are
imported (a second or more), so a Ctrl-C during start-up ends the node as cleanly as one
while it runs: no traceback, exit code 0. rclpy's own signal handlers are not installed
(``StopRequest`` takes their place): they shut the context down from a signal, while the
executor's timers may still run on it (a race that can abort the process); here the
signal only asks the spin loop to stop, and the node shuts down in order: the executor,
the node, then the context. A second signal while stopping raises KeyboardInterrupt.
"""

import sys

from .stopping import StopRequest


def main(args=None):
    """Run attitude_node (quat_tools.attitude_node.main) with the stop request set first."""
    stop = StopRequest.install()
    try:
        from .attitude_node import main as run
    except KeyboardInterrupt:
        return 0                              # a second Ctrl-C during the imports
    if stop.requested():
        return 0                              # stopped while starting: nothing to undo
    return run(args, stop)


if __name__ == '__main__':
    sys.exit(main())
