"""
The core's formulas for one message, in Python floats (tuples in, tuples out).

The per-message paths (the node's engine, the sensor frames) convert one message at a
time, where numpy's call overhead would be most of the cost; these are the component
formulas the array functions use (``multiply``, ``rotate``), so that one message and a
batch of rows give the same numbers. Public and documented, as the rest of the core:

- ``hamilton(p, q)``: the Hamilton product p * q (MATH 2.6.1);
- ``rotate_vector(q, v)``: q (0, v) q* for a unit q (MATH 2.6.3);
- ``rotate_floats(q, v)``: the same, safe where an intermediate overflows (raises
  InvalidInputError ``overflow`` only when the rotated vector is beyond float64).
"""

from ._kernels import hamilton, rotate_vector
from ._samples import rotate_floats

__all__ = ['hamilton', 'rotate_floats', 'rotate_vector']
