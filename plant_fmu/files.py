"""Writing output files: refuse unless forced, validate every target first, write atomically.

Every file swreg writes goes through this module, so that

* an existing file is never replaced unless the caller says so (``--force``);
* every target of a command is checked (folder exists and is writable, the
  name has the right suffix, the target is not a folder, it does not exist
  yet) *before* any work starts, and all problems are reported at once;
* a file appears complete or not at all: it is written under a temporary name
  in the target's folder and renamed onto the target (``os.replace``), so a
  failure or Ctrl-C leaves neither a half-written file nor a temporary one;
* files get the usual mode ``0666 & ~umask`` (0644 under the common umask),
  whatever the temporary-file machinery used.

:func:`check_targets` validates, :func:`atomic_write` writes one file,
:class:`Staging` (via :func:`staged`) builds several files and moves them into
place only when all of them were built, and :func:`install` moves one built
file onto its target.
"""

import contextlib
import os
import shutil
import tempfile
from pathlib import Path

from .errors import OutputError

__all__ = ["Staging", "atomic_write", "check_target", "check_targets", "file_mode", "install", "staged"]


def file_mode():
    """The mode a newly created file gets from ``open()``: ``0o666 & ~umask``."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


def _nearest_existing(folder):
    folder = Path(folder)
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent
    return folder


def _target_problem(path, force, suffix, create_parents):
    """The reason ``path`` cannot be written, or ``None``."""
    if suffix is not None:
        suffixes = (suffix,) if isinstance(suffix, str) else tuple(suffix)
        if path.suffix.lower() not in suffixes:
            return f"{path}: the file name must end in {' or '.join(suffixes)}"
    if path.is_dir():
        return f"{path} is a folder; expected a file name"
    if (path.exists() or path.is_symlink()) and not force:
        return f"{path} exists already; not overwriting it (use --force)"
    parent = path.parent
    if not parent.exists():
        if not create_parents:
            return f"folder {parent} does not exist"
        base = _nearest_existing(parent)
        if not base.is_dir():
            return f"{base} is not a folder, so {parent} cannot be created"
        if not os.access(base, os.W_OK | os.X_OK):
            return f"cannot create folder {parent}: {base} is not writable"
        return None
    if not parent.is_dir():
        return f"{parent} is not a folder"
    if not os.access(parent, os.W_OK | os.X_OK):
        return f"cannot write into folder {parent} (permission denied)"
    return None


def check_target(path, force=False, suffix=None, create_parents=False, error=OutputError):
    """Check that ``path`` can be written; return it as a :class:`~pathlib.Path`.

    Parameters
    ----------
    path : path-like
        The file to write.
    force : bool
        Allow replacing an existing file (never a folder).
    suffix : str or sequence of str, optional
        Accepted file name endings (lower case, with the dot: ``".fmu"``).
    create_parents : bool
        Accept a missing folder that can be created.
    error : type
        The exception raised (a :class:`~plant_fmu.errors.SwregError`).

    Raises
    ------
    OutputError (or ``error``)
        Naming the target and the problem.
    """
    return check_targets([path], force, suffix=suffix, create_parents=create_parents, error=error)[0]


def check_targets(paths, force=False, suffix=None, create_parents=False, error=OutputError):
    """Check every target in ``paths`` before any of them is written.

    ``paths`` is a sequence of paths, or of ``(path, suffix)`` pairs to give a
    suffix per target (``suffix`` applies to plain paths).  All problems are
    reported in one :class:`OutputError` (``"; "``-separated); the same target
    given twice is a problem too.  Returns the targets as Paths.
    """
    targets, problems, seen = [], [], {}
    for item in paths:
        path, sfx = (item if isinstance(item, tuple) else (item, suffix))
        path = Path(path)
        key = os.path.abspath(path)
        if key in seen:
            problems.append(f"{path} is given as two outputs")
        seen[key] = path
        problem = _target_problem(path, force, sfx, create_parents)
        if problem:
            problems.append(problem)
        targets.append(path)
    if problems:
        raise error("; ".join(problems))
    return targets


def _os_error(path, exc):
    reason = exc.strerror or str(exc)
    return OutputError(f"cannot write {path}: {reason}")


def install(built, target):
    """Move the finished file ``built`` onto ``target`` (atomic on one file system), mode ``0666 & ~umask``."""
    built, target = Path(built), Path(target)
    try:
        os.chmod(built, file_mode())
        try:
            os.replace(built, target)
        except OSError:
            if built.parent.stat().st_dev == target.parent.stat().st_dev:
                raise
            # another file system: copy beside the target, then rename
            fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".part", dir=target.parent)
            os.close(fd)
            try:
                shutil.copyfile(built, tmp)
                os.chmod(tmp, file_mode())
                os.replace(tmp, target)
            finally:
                if os.path.exists(tmp):
                    os.remove(tmp)
            os.remove(built)
    except OSError as exc:
        raise _os_error(target, exc) from None
    return target


def atomic_write(path, data, force=False, suffix=None, error=OutputError):
    """Write one file atomically, after :func:`check_target`.

    Parameters
    ----------
    path : path-like
        The target file.
    data : str, bytes or callable
        The content (``str`` is written as UTF-8), or a function called with
        a temporary path (same folder and suffix as the target) that writes
        the file.
    force : bool
        Replace an existing file.
    suffix : str or sequence of str, optional
        Accepted file name endings.
    error : type
        The exception raised when the target is refused.

    Returns
    -------
    pathlib.Path
    """
    path = check_target(path, force, suffix, error=error)
    with staged([path], force=True) as stage:
        tmp = stage[path]
        if callable(data):
            data(tmp)
        else:
            try:
                tmp.write_bytes(data.encode("utf-8") if isinstance(data, str) else bytes(data))
            except OSError as exc:
                raise _os_error(path, exc) from None
    return path


class Staging:
    """Temporary paths for a set of targets; see :func:`staged`.

    ``stage[target]`` (or ``stage.path(target)``) is the temporary path to
    build ``target`` at: same name, in a hidden folder ``.swreg-*`` beside the
    target, so it is on the same file system and keeps its suffix.
    """

    def __init__(self, targets):
        self.targets = [Path(t) for t in targets]
        self._folders = {}
        self._created = []

    def path(self, target):
        target = Path(target)
        if target not in self.targets:
            raise OutputError(f"{target} is not one of the staged outputs")
        parent = target.parent
        key = os.path.abspath(parent)
        if key not in self._folders:
            missing = []
            folder = parent
            while not folder.exists():
                missing.append(folder)
                folder = folder.parent
            try:
                for folder in reversed(missing):
                    folder.mkdir()
                    self._created.append(folder)
                self._folders[key] = Path(tempfile.mkdtemp(prefix=".swreg-", dir=parent))
            except OSError as exc:
                raise _os_error(target, exc) from None
        return self._folders[key] / target.name

    __getitem__ = path

    def commit(self):
        """Move every staged file onto its target (all must have been built)."""
        built = [(self.path(t), t) for t in self.targets]
        missing = [str(t) for b, t in built if not b.is_file()]
        if missing:
            raise OutputError(f"not written: {', '.join(missing)}")
        for b, t in built:
            install(b, t)
        self._created = []

    def cleanup(self):
        """Remove the staging folders, and folders created for the targets if they stayed empty."""
        for folder in self._folders.values():
            shutil.rmtree(folder, ignore_errors=True)
        self._folders = {}
        for folder in reversed(self._created):
            with contextlib.suppress(OSError):
                folder.rmdir()
        self._created = []


@contextlib.contextmanager
def staged(targets, force=False, suffix=None, create_parents=True):
    """Validate ``targets``, give temporary paths to build them at, and move them into place at the end.

    Parameters
    ----------
    targets : sequence of path-like or (path, suffix) pairs
        Every file the operation writes (see :func:`check_targets`).
    force : bool
        Replace existing files.
    suffix : str or sequence of str, optional
    create_parents : bool
        Create missing folders (removed again when nothing was written).

    Yields
    ------
    Staging
        ``stage[target]`` is where to build ``target``.

    Notes
    -----
    When the block ends normally, every target must have been built; they are
    moved into place one rename each.  When it raises (or on Ctrl-C), nothing
    is moved and the temporary files are removed.
    """
    paths = check_targets(targets, force, suffix=suffix, create_parents=create_parents)
    stage = Staging(paths)
    try:
        yield stage
        stage.commit()
    finally:
        stage.cleanup()
