"""Reading a user's files: what a path is, and the one strict JSON reader of specs and designs."""

import json
import os
from pathlib import Path

from .errors import OutputError
from .files import _kind

__all__ = ["MAX_INT_DIGITS", "check_input", "read_json"]

#: integers with more digits than this are refused when a JSON file is read (no float holds them)
MAX_INT_DIGITS = 400


def check_input(path, what, error=OutputError):
    """Check that ``path`` is an existing regular file (following links); return it as a Path.

    Parameters
    ----------
    path : path-like
    what : str
        What the file is, for messages (``"spec file"``, ``"FMU file"``).
    error : type
        The exception raised.
    """
    path = Path(path)
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise error(f"{what} {path} does not exist") from None
    except OSError as exc:
        raise error(f"cannot read {what} {path}: {exc.strerror or exc}") from None
    kind = _kind(st.st_mode)
    if kind is not None:
        raise error(f"{what} {path} is {kind}, not a file")
    return path


def _no_duplicates(error, where):
    def hook(pairs):
        seen = set()
        for key, _ in pairs:
            if key in seen:
                raise error(f"{where}: the key {key!r} appears twice in one object")
            seen.add(key)
        return dict(pairs)

    return hook


def _int_parser(error, where):
    def parse(text):
        digits = len(text.lstrip("-"))
        if digits > MAX_INT_DIGITS:
            raise error(f"{where}: an integer of {digits} digits is too large (no number of swreg needs more "
                        f"than {MAX_INT_DIGITS})")
        return int(text)

    return parse


def _no_constant(error, where):
    def parse(name):
        raise error(f"{where}: {name} is not a JSON number (give finite numbers)")

    return parse


def read_json(path, what, error=OutputError):
    """Read a JSON file strictly: the one reader of specs and designs.

    Refused with one ``error`` line each: a missing path, a folder or special
    file, text that is not UTF-8 or not JSON, a key given twice in one object
    (naming it), ``NaN``/``Infinity``, an integer of more than
    :data:`MAX_INT_DIGITS` digits, and nesting too deep to decode.
    """
    path = check_input(path, what, error)
    where = f"{what} {path}"
    try:
        text = path.read_bytes().decode("utf-8")
    except UnicodeDecodeError as exc:
        raise error(f"{where} is not valid JSON: it is not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    except OSError as exc:
        raise error(f"cannot read {where}: {exc.strerror or exc}") from None
    try:
        return json.loads(text, object_pairs_hook=_no_duplicates(error, where),
                          parse_int=_int_parser(error, where), parse_constant=_no_constant(error, where))
    except json.JSONDecodeError as exc:
        raise error(f"{where} is not valid JSON: {exc}") from None
    except RecursionError:
        raise error(f"{where} is nested too deeply to be a spec or a design") from None
