"""
Exceptions raised by the core for bad input; all are ``ValueError`` subclasses.

Each carries ``reason``, a short stable key (``'zero_norm'``, ``'not_orthonormal'``, ...)
that callers can count by, beside the human-readable message with the evidence.
"""


class QuatToolsError(ValueError):
    """Bad input to the core: the message says what is wrong, ``reason`` names the kind."""

    def __init__(self, message, reason='invalid'):
        super().__init__(message)
        self.reason = reason


class InvalidQuaternionError(QuatToolsError):
    """A quaternion that cannot be used: wrong shape, zero, non-finite or off-unit norm."""


class InvalidRotationError(QuatToolsError):
    """A rotation that cannot be used: wrong shape, non-finite, non-orthonormal or det <= 0."""


class InvalidInputError(QuatToolsError):
    """Another input that cannot be used: a vector, an angular velocity, a time step."""
