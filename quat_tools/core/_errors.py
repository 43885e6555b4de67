"""Exceptions raised by the core for bad input; both are ``ValueError`` subclasses."""


class InvalidQuaternionError(ValueError):
    """A quaternion that cannot be used: wrong shape, zero, non-finite or off-unit norm."""


class InvalidRotationError(ValueError):
    """A rotation that cannot be used: wrong shape, non-finite, non-orthonormal or det <= 0."""
