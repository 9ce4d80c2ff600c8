"""The checks of :meth:`VoterBank.step`'s inputs: shapes, numbers and 0/1 flags.

A voter that reshapes whatever it gets, or reads the string ``"0"`` as a valid
signal, defeats the validity bits it exists to honour. So every input is
refused unless it has one of the shapes the bank documents and, for the input
validities and the Reset, holds only booleans or the numbers 0 and 1: a NaN, a
2, a -1, a 0.5 or a string is an error (``ValueError`` naming the expected
shape or the bad value), never a valid signal or a Reset.

The bank's fast path (float64 values and bool flags of exactly the bank's
shapes, as the gateway and the benchmarks pass them) skips these functions.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

#: dtype kinds accepted as numbers: bool, signed and unsigned integers, floats (not
#: "m" durations nor "M" date-times)
_NUMBER_KINDS = frozenset("biuf")


def _shape_text(shape: tuple[int | str, ...]) -> str:
    return "(" + ", ".join(str(d) for d in shape) + ("," if len(shape) == 1 else "") + ")"


def expected_text(shapes: Sequence[tuple[int | str, ...]], meaning: Sequence[str]) -> str:
    """``(2, 4) (lanes x signals)``, or ``(1, 4) (lanes x signals) or (4,) (signals)``."""
    return " or ".join(
        f"{_shape_text(s)} ({m})" if m else _shape_text(s)
        for s, m in zip(shapes, meaning, strict=True)
    )


_ALL_NUMBERS = object()


def _first_not_number(a: np.ndarray) -> object:
    """The first element that is not a real number, or ``_ALL_NUMBERS``.

    A duration is no number either, though numpy makes ``np.timedelta64`` an integer.
    """
    for item in a.flat:
        if isinstance(item, np.timedelta64) or not isinstance(
            item, bool | int | float | np.bool_ | np.integer | np.floating
        ):
            return item
    return _ALL_NUMBERS


def _numbers(a: np.ndarray, data: ArrayLike, name: str, what: str) -> np.ndarray:
    """``a`` as a numeric array; an object array of numbers is converted, anything else refused.

    The element named in the error is the caller's own (``data`` read as objects),
    not its text form in a string array that numpy made of a mixed list.
    """
    if a.dtype.kind in _NUMBER_KINDS:
        return a
    bad = _first_not_number(a)
    if bad is _ALL_NUMBERS:
        return a.astype(np.float64)
    if a.dtype.kind != "O":
        own = _first_not_number(np.asarray(data, dtype=object))
        bad = bad if own is _ALL_NUMBERS else own
    if isinstance(bad, np.datetime64 | np.timedelta64):
        # their .item() may be a bare int: "got 1 (int)" would name an allowed 0/1
        raise ValueError(f"{name} must be {what}, got {bad!r}")
    if isinstance(bad, np.generic):
        bad = bad.item()
    raise ValueError(f"{name} must be {what}, got {bad!r} ({type(bad).__name__})")


def _as_array(data: ArrayLike, name: str, expected: str) -> np.ndarray:
    try:
        return np.asarray(data)
    except (ValueError, TypeError):  # a ragged nesting
        raise ValueError(f"{name} must have shape {expected}, got a ragged sequence") from None


def _shaped(
    a: np.ndarray, name: str, shapes: Sequence[tuple[int, ...]], expected: str
) -> np.ndarray:
    """``a`` reshaped to ``shapes[0]`` if its shape is one of ``shapes``; -1 matches any length."""
    for shape in shapes:
        if len(shape) == a.ndim and all(w in (-1, d) for w, d in zip(shape, a.shape)):
            free = [d for w, d in zip(shape, a.shape) if w == -1]  # the cycle count, if any
            return a.reshape(tuple(free[0] if w == -1 else w for w in shapes[0]))
    raise ValueError(f"{name} must have shape {expected}, got {a.shape}")


def values(
    data: ArrayLike, shapes: Sequence[tuple[int, ...]], expected: str, name: str = "values"
) -> np.ndarray:
    """The sensor values as float64 of shape ``shapes[0]`` (NaN and inf are data: invalid)."""
    a = _as_array(data, name, expected)
    a = _numbers(_shaped(a, name, shapes, expected), data, name, "real numbers")
    return a.astype(np.float64, copy=False)


def flags(
    data: ArrayLike, shapes: Sequence[tuple[int, ...]], expected: str, name: str
) -> np.ndarray:
    """Input validities or Reset as bool of shape ``shapes[0]``: only booleans, 0 and 1."""
    a = _as_array(data, name, expected)
    a = _numbers(_shaped(a, name, shapes, expected), data, name, "0/1 or booleans")
    if a.dtype.kind == "b":
        return a
    bad = (a != 0) & (a != 1)  # NaN is neither
    if np.count_nonzero(bad):
        raise ValueError(f"{name} must be 0/1 or booleans, got {a[bad].flat[0].item()!r}")
    out: np.ndarray = a != 0
    return out
