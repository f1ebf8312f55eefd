"""The few array operations a compiled helper reward needs, in float64 numpy.

A compiled expression is one tree of closures; each closure calls ``ns.<operation>`` on the namespace it was
given, so the set of operations the language can reach is this one closed list. Python operators (``+``,
``<``, ``**``, ...) work on arrays directly and need no entry here. Helper rewards are always evaluated on
numpy batches (the trainer, the exported reward and the API all hold numpy); tensors are refused up front.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable
from typing import Any

import numpy as np

Array = Any
"""A numpy array (kept loose: the compiled closures only use operators and this namespace's operations)."""


_COLUMN_LOOP_MAX_WIDTH = 8


def _reduce_columns(pairwise: np.ufunc, reduce: Callable[..., Array], x: Array) -> Array:
    """``reduce(x, axis=-1)``, as a loop over columns when there are few (about 10x faster for 100k x 3).

    NaN propagates either way: ``np.maximum``/``np.minimum`` return NaN if either input is NaN.
    """
    width = x.shape[-1]
    if width > _COLUMN_LOOP_MAX_WIDTH:
        return reduce(x, axis=-1)
    result = np.array(x[..., 0], dtype=np.float64)
    for column in range(1, width):
        pairwise(result, x[..., column], out=result)
    return result


class ArrayNamespace:
    """The operations compiled closures call, in float64 numpy (``where``/``minimum``/``maximum`` take Python
    numbers mixed with arrays, as numpy does)."""

    abs = staticmethod(np.abs)
    sqrt = staticmethod(np.sqrt)
    exp = staticmethod(np.exp)
    log = staticmethod(np.log)
    sin = staticmethod(np.sin)
    cos = staticmethod(np.cos)
    tan = staticmethod(np.tan)
    tanh = staticmethod(np.tanh)
    sign = staticmethod(np.sign)
    isfinite = staticmethod(np.isfinite)
    logical_and = staticmethod(np.logical_and)
    logical_or = staticmethod(np.logical_or)
    logical_not = staticmethod(np.logical_not)
    minimum = staticmethod(np.minimum)
    maximum = staticmethod(np.maximum)

    def asfloat(self, x: Array) -> Array:
        """``x`` in float64 (a view when it already is)."""
        return np.asarray(x, dtype=np.float64)

    def column(self, x: Array, index: int) -> Array:
        """Column ``index`` of a ``[B, n]`` batch, as ``[B]`` float64."""
        return self.asfloat(x[:, index])

    def where(self, condition: Array | bool, a: Array | float, b: Array | float) -> Array:
        return np.where(condition, a, b)

    def from_bool(self, mask: Array) -> Array:
        """1.0 where ``mask`` is true, 0.0 elsewhere."""
        return np.asarray(mask, dtype=np.float64)

    def truthy(self, x: Array | float) -> Array:
        """Python's truth rule, elementwise: non-zero (NaN included) is true."""
        return np.not_equal(x, 0.0)

    def sum_last(self, x: Array) -> Array:
        # numpy's reduction over a short last axis is 3-4x slower than einsum's loop (1.5 vs 0.4 ms for
        # 100k x 3); the summation order differs, so results agree to rounding only.
        return np.einsum("...i->...", x)

    def max_last(self, x: Array) -> Array:
        return _reduce_columns(np.maximum, np.max, x)

    def min_last(self, x: Array) -> Array:
        return _reduce_columns(np.minimum, np.min, x)

    def uniform(self, rng: np.random.Generator, size: int) -> Array:
        """``size`` draws from U[-1, 1) of ``rng``."""
        return rng.uniform(-1.0, 1.0, size=size)

    def full(self, size: int, value: float) -> Array:
        return np.full(size, value, dtype=np.float64)

    def count(self, mask: Array) -> int:
        """Number of true entries."""
        return int(np.count_nonzero(mask))

    def clip_symmetric(self, x: Array, bound: float) -> Array:
        """``x`` clipped to ``[-bound, bound]``, as a new array."""
        return np.clip(x, -bound, bound)

    def error_state(self) -> contextlib.AbstractContextManager[object]:
        """Context in which domain errors (log of a negative, 1/0) give NaN/inf silently."""
        return np.errstate(all="ignore")


NUMPY = ArrayNamespace()
"""The float64 numpy namespace (also used to fold constant sub-expressions at compile time)."""


def require_numpy(arrays: tuple[Array, ...]) -> None:
    """Check that every field of a batch is a numpy array.

    Raises:
        ValueError: a field is something else (a torch tensor, a list): a programming error of the caller.
    """
    kinds = sorted({type(array).__name__ for array in arrays if not isinstance(array, np.ndarray)})
    if kinds:
        raise ValueError(f"HelperInputs must be numpy arrays, got {', '.join(kinds)}")
