"""
One place that validates arrays and scalars and names them in its errors.

Every public numerical entry point of the package checks its inputs through these helpers, so a
bad value always produces the same kind of message: which argument, what was expected, what came.
"""

from typing import Optional, Sequence, Tuple, Union

import numpy as np

ShapeSpec = Tuple[Optional[int], ...]


class InputError(ValueError):
    """An argument has the wrong shape, a non-finite value or a value out of its range."""


def as_array(name: str, value, shape: Union[ShapeSpec, int, None] = None,
             finite: bool = True) -> np.ndarray:
    """
    Return ``value`` as a float64 array, checked against ``shape`` (``None`` = any size).

    ``shape`` may be an int (a 1-D vector of that length) or a tuple whose ``None`` entries
    accept any size. Non-finite entries raise :class:`InputError` unless ``finite`` is False.
    """
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f'{name} must be numeric, got {value!r}') from exc
    if shape is not None:
        expected = (shape,) if isinstance(shape, int) else tuple(shape)
        if arr.ndim != len(expected) or any(
                e is not None and e != a for e, a in zip(expected, arr.shape)):
            shown = tuple('any' if e is None else e for e in expected)
            raise InputError(f'{name} must have shape {shown}, got {arr.shape}')
    if finite and not np.isfinite(arr).all():
        raise InputError(f'{name} must be finite, got {arr.tolist()!r}')
    return arr


def as_scalar(name: str, value, low: Optional[float] = None, high: Optional[float] = None,
              low_inclusive: bool = True, high_inclusive: bool = True) -> float:
    """Return ``value`` as a finite float within [low, high] (bounds optional), or raise."""
    if isinstance(value, (str, bytes)):   # float('0.5') would pass and the str be kept
        raise InputError(f'{name} must be a number, got {value!r}')
    try:
        number = float(value)
    except (TypeError, ValueError) as exc:
        raise InputError(f'{name} must be a number, got {value!r}') from exc
    if not np.isfinite(number):
        raise InputError(f'{name} must be finite, got {number!r}')
    too_low = low is not None and (number < low if low_inclusive else number <= low)
    too_high = high is not None and (number > high if high_inclusive else number >= high)
    if too_low or too_high:
        lo = '-inf' if low is None else f'{low:g}'
        hi = 'inf' if high is None else f'{high:g}'
        left = '[' if low_inclusive else '('
        right = ']' if high_inclusive else ')'
        raise InputError(
            f'{name} = {number:g} is outside the allowed range {left}{lo}, {hi}{right}')
    return number


def as_int(name: str, value, low: Optional[int] = None) -> int:
    """Return ``value`` as an int (Python or numpy integer, not bool) >= ``low``, or raise."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or (
            low is not None and value < low):
        bound = '' if low is None else f' >= {low}'
        raise InputError(f'{name} must be an integer{bound}, got {value!r}')
    return int(value)


def check_keys(name: str, given: Sequence[str], allowed: Sequence[str]) -> None:
    """Raise :class:`InputError` naming any key of ``given`` that is not in ``allowed``."""
    unknown = sorted(set(given) - set(allowed))
    if unknown:
        raise InputError(f'unknown {name} key(s) {unknown}; allowed: {sorted(allowed)}')
