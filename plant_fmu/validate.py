"""The checks of input values every module uses: matrices, vectors, fields, positive numbers.

Messages follow one pattern, e.g. ``matrix B of mode 2 has 5 rows; expected 6``,
``unknown field 'X' in mode 1; allowed: A, B, ...``, ``sampling_time_s must be a
positive finite number of seconds; got -1``.
"""

import numbers

import numpy as np

from .errors import ParameterTypeError, SpecError, SpecTypeError

__all__ = ["MAX_ENTRY", "as_matrix", "as_vector", "bounded", "check_fields", "expect_type", "positive_int",
           "positive_number", "where_text"]


#: the largest magnitude a matrix entry of a spec or a design may have: beyond it the products of the loop that
#: synthesis and verification form overflow (a gain of 1e60, or B = 1e300, made them fail on infinities)
MAX_ENTRY = 1e15


def bounded(arr, where, error=SpecError, limit=MAX_ENTRY):
    """``arr`` (a 2-D array), or ``error`` naming the first entry beyond ``limit`` in magnitude."""
    big = np.argwhere(np.abs(arr) > limit)
    if big.size:
        at = tuple(big[0])
        raise error(f"{where} has the entry {arr[at]:.3g} at row {at[0] + 1}, column {at[1] + 1}; entries "
                    f"beyond {limit:.0e} in magnitude are refused (the loop's products would overflow)")
    return arr


def expect_type(value, types, name, takes, optional=False):
    """Raise :class:`ParameterTypeError` unless ``value`` is an instance of ``types`` (or ``None`` if ``optional``).

    ``name`` is the parameter, ``takes`` what it takes (``"a SwitchingSystem (load_spec(path) reads a file)"``).
    """
    if (value is None and optional) or isinstance(value, types):
        return value
    raise ParameterTypeError(f"{name} must be {takes}; got {type(value).__name__} {value!r:.60}")


def check_fields(found, allowed, where, error=SpecError):
    """Raise ``error`` naming every key of ``found`` that is not in ``allowed`` (``where``: the object's name)."""
    extra = sorted(set(found) - set(allowed))
    if extra:
        raise error(f"unknown field{'s' if len(extra) > 1 else ''} {', '.join(map(repr, extra))} in {where}; "
                    f"allowed: {', '.join(sorted(allowed))}")


def positive_number(value, what, error=SpecError, unit="", allow_zero=False):
    """``value`` as a float, or ``error`` unless it is a finite number > 0 (``>= 0`` with ``allow_zero``).

    Booleans, strings, NaN, infinities and numbers too large for a float are refused; ``unit`` ends the
    message (``"seconds"``).
    """
    kind = "non-negative" if allow_zero else "positive"
    text = f"{what} must be a {kind} finite number" + (f" of {unit}" if unit else "")
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (numbers.Real, np.number)):
        raise error(f"{text}; got {value!r}")
    try:
        number = float(value)
    except OverflowError:
        raise error(f"{text}; got a number too large for a float") from None
    if not np.isfinite(number) or number < 0 or (number == 0 and not allow_zero):
        raise error(f"{text}; got {value!r}")
    return number


def positive_int(value, what, error=SpecError, allow_zero=False):
    """``value`` as an int, or ``error`` unless it is an integer > 0 (``>= 0`` with ``allow_zero``)."""
    ok = isinstance(value, (numbers.Integral, np.integer)) and not isinstance(value, (bool, np.bool_))
    if not ok or value < (0 if allow_zero else 1):
        raise error(f"{what} must be a {'non-negative' if allow_zero else 'positive'} integer; got {value!r}")
    return int(value)


def where_text(name, mode=None, kind="matrix"):
    """Return ``"matrix B of mode 2"`` style text naming a value."""
    text = f"{kind} {name}"
    if mode is not None:
        text += f" of mode {mode}"
    return text


def _is_number(v):
    return isinstance(v, (numbers.Real, np.number)) and not isinstance(v, (bool, np.bool_))


def _describe(v):
    """JSON-like wording for a non-number entry."""
    if v is None:
        return "null"
    if isinstance(v, (bool, np.bool_)):
        return f"the boolean {'true' if v else 'false'}"
    if isinstance(v, str):
        return f"the string {v!r} (numbers must not be quoted)"
    return f"a {type(v).__name__} {v!r}"


def _first_non_number(value, index=()):
    """``(index, entry)`` of the first entry of nested lists that is not a real number, else ``None``."""
    if isinstance(value, np.ndarray):
        if value.dtype.kind in "iuf":
            return None
        if value.dtype.kind == "b" and value.size:
            return index + (0,) * value.ndim, bool(value.flat[0])
        value = value.tolist()
    if isinstance(value, (list, tuple)):
        for k, item in enumerate(value):
            found = _first_non_number(item, index + (k,))
            if found is not None:
                return found
        return None
    return None if _is_number(value) else (index, value)


def _position(index, matrix):
    if matrix and len(index) == 2:
        return f"at row {index[0] + 1}, column {index[1] + 1}"
    return "at position " + ", ".join(str(i + 1) for i in index)


def _check_entries(value, where, matrix):
    found = _first_non_number(value)
    if found is not None:
        index, entry = found
        raise SpecTypeError(f"{where} has a non-number entry {_position(index, matrix)}: {_describe(entry)}")


def _float_array(value, where, error):
    try:
        return np.array(value, dtype=float)
    except OverflowError:
        raise error(f"{where} has an entry too large for a float (beyond 1.8e308)") from None
    except (TypeError, ValueError) as exc:
        raise SpecTypeError(f"{where} must contain only numbers ({exc})") from None


def as_matrix(value, name, *, mode=None, rows=None, cols=None, error=SpecError):
    """Convert ``value`` to a finite 2-D float array and check its shape.

    Parameters
    ----------
    value : array_like
        Nested lists (rows first) or an array.
    name : str
        The matrix's name in messages (``"A"``, ``"N"`` ...).
    mode : int, optional
        The mode the matrix belongs to, for messages.
    rows, cols : int, optional
        Expected number of rows and columns; ``None`` accepts any.
    error : type
        Exception class raised for a value error (shape, NaN).

    Returns
    -------
    numpy.ndarray
        A new float64 array of shape ``(rows, cols)``.

    Raises
    ------
    SpecTypeError
        The value is not numeric.
    SpecError (or ``error``)
        Wrong number of dimensions, wrong shape, ragged rows, NaN or Inf.
    """
    where = where_text(name, mode)
    if isinstance(value, (str, bytes, dict)) or value is None:
        raise SpecTypeError(f"{where} must be a list of rows of numbers; got {type(value).__name__}")
    if isinstance(value, (list, tuple)) and len(value) > 0 and all(
        isinstance(r, (list, tuple)) for r in value
    ):
        lengths = {len(r) for r in value}
        if len(lengths) > 1:
            raise error(f"{where} has rows of different lengths {sorted(lengths)}")
    _check_entries(value, where, matrix=True)
    arr = _float_array(value, where, error)
    if arr.ndim == 1 and arr.size == 0:
        arr = arr.reshape(0, 0 if cols is None else cols)
    if arr.ndim != 2:
        raise error(f"{where} must be 2-dimensional (a list of rows); got {arr.ndim} dimension(s)")
    if rows is not None and arr.shape[0] != rows:
        raise error(f"{where} has {arr.shape[0]} rows; expected {rows}")
    if cols is not None and arr.shape[1] != cols:
        raise error(f"{where} has {arr.shape[1]} columns; expected {cols}")
    if not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise error(
            f"{where} has a non-finite entry {arr[tuple(bad)]} at row {bad[0] + 1}, column {bad[1] + 1}"
        )
    return arr


def as_vector(value, name, *, size=None, error=SpecError):
    """Convert ``value`` to a finite 1-D float array, optionally of length ``size``."""
    where = where_text(name, kind="vector")
    if isinstance(value, (str, bytes, dict)) or value is None:
        raise SpecTypeError(f"{where} must be a list of numbers; got {type(value).__name__}")
    if isinstance(value, (bool, np.bool_)):
        raise SpecTypeError(f"{where} must be a list of numbers; got {_describe(value)}")
    if isinstance(value, numbers.Number):
        value = [value]
    _check_entries(value, where, matrix=False)
    arr = _float_array(value, where, error)
    if arr.ndim != 1:
        raise error(f"{where} must be 1-dimensional; got {arr.ndim} dimension(s)")
    if size is not None and arr.shape[0] != size:
        raise error(f"{where} has {arr.shape[0]} entries; expected {size}")
    if not np.all(np.isfinite(arr)):
        k = int(np.argwhere(~np.isfinite(arr))[0][0])
        raise error(f"{where} has a non-finite entry {arr[k]} at position {k + 1}")
    return arr
