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
  whatever the temporary-file machinery used;
* only regular files (and absent names) are ever replaced: a FIFO, a device
  node, a socket or a folder given as an output is refused, even with
  ``--force``.

:func:`check_targets` validates, :func:`atomic_write` writes one file,
:class:`Staging` (via :func:`staged`) builds several files and moves them into
place only when all of them were built, and :func:`install` moves one built
file onto its target.  An output *folder* (``reproduce``, ``export``) is
checked by :func:`check_out_dir` and written through :class:`OutputFolder`:
claimed exclusively (a lock), built whole in a staging folder and swapped in
with one rename.  Reading a user's files is
:mod:`plant_fmu.inputs` (``check_input``, ``read_json``).
"""

import contextlib
import contextvars
import os
import shutil
import stat
import tempfile
from pathlib import Path

from .errors import OutputError, SwregError

__all__ = ["OutputFolder", "Staging", "atomic_write", "check_out_dir", "check_target", "check_targets", "file_mode",
           "force_hint", "install", "staged"]

#: how a refusal tells the user to replace files: ``overwrite=True`` in the API, ``--force`` on the command line
_FORCE_HINT = contextvars.ContextVar("swreg_force_hint", default="overwrite=True")
_KINDS = ((stat.S_ISFIFO, "a named pipe (FIFO)"), (stat.S_ISCHR, "a character device"),
          (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket"), (stat.S_ISDIR, "a folder"))


def force_hint(text=None):
    """The option that allows replacing files, as refusals name it; ``force_hint("--force")`` sets it.

    The command line sets ``"--force"`` (for the rest of its context); the API's default is ``"overwrite=True"``.
    """
    if text is not None:
        _FORCE_HINT.set(text)
    return _FORCE_HINT.get()


def _kind(mode):
    """``"a named pipe (FIFO)"`` ... for a special file or folder mode, ``None`` for a regular file."""
    return next((name for test, name in _KINDS if test(mode)), None if stat.S_ISREG(mode) else "a special file")


def file_mode():
    """The mode a new file gets from ``open()``: ``0o666 & ~umask``."""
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
    if path.exists() or path.is_symlink():
        kind = _kind(path.stat().st_mode) if path.exists() else None
        if kind is not None:
            return f"{path} is {kind}; swreg replaces only regular files, even with {force_hint()}"
        if not force:
            return f"{path} exists already; not overwriting it (use {force_hint()})"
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
    reported in one :class:`OutputError` (``"; "``-separated, each problem once:
    an unwritable folder is named once, not once per file in it); the same
    target given twice, and an empty name, are problems too.  Returns the
    targets as Paths.
    """
    targets, problems, seen = [], [], {}
    for item in paths:
        path, sfx = (item if isinstance(item, tuple) else (item, suffix))
        if str(path).strip() == "":
            raise error("an output file name is empty")
        path = Path(path)
        key = os.path.abspath(path)
        if key in seen:
            problems.append(f"{path} is given as two outputs")
        seen[key] = path
        problem = _target_problem(path, force, sfx, create_parents)
        if problem and problem not in problems:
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
        try:
            if callable(data):
                data(tmp)
            else:
                tmp.write_bytes(data.encode("utf-8") if isinstance(data, str) else bytes(data))
        except OSError as exc:  # disk full, quota, ...: name the target, not the temporary file
            raise _os_error(path, exc) from None
    return path


def _make_folders(folder, created):
    """Create ``folder`` and its missing parents, appending each one created to ``created`` (parents first)."""
    missing = []
    while not folder.exists():
        missing.append(folder)
        folder = folder.parent
    for folder in reversed(missing):
        try:
            folder.mkdir()
        except FileExistsError:  # another run made it meanwhile: not ours to remove (the lock decides)
            continue
        created.append(folder)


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
            try:
                _make_folders(parent, self._created)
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


def check_out_dir(out_dir, force=False, names=(), empty=True):
    """Check that ``out_dir`` can take a command's output folder; return it as a Path.

    The folder may be absent (it is created, with missing parents) or empty.
    A non-empty one is refused unless ``force`` (with ``empty=False``, only
    when one of ``names`` is in it), and then every name of ``names`` found in
    it must be a regular file: swreg replaces only its own files, never a
    folder, FIFO or device.  One :class:`OutputError` names every problem.
    """
    if str(out_dir).strip() == "":
        raise OutputError("the output folder name is empty")
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        kind = _kind(out_dir.stat().st_mode)
        raise OutputError(f"{out_dir} exists and is {kind or 'a file'}, not a folder")
    if not out_dir.exists():
        check_target(out_dir / "x", create_parents=True)
        return out_dir
    if not os.access(out_dir, os.W_OK | os.X_OK):
        raise OutputError(f"cannot write into folder {out_dir} (permission denied)")
    if empty and not force and any(out_dir.iterdir()):
        raise OutputError(f"output folder {out_dir} exists and is not empty; not overwriting it "
                          f"(use {force_hint()} to replace swreg's files in it)")
    check_targets([out_dir / name for name in names], force=force)
    return out_dir


class OutputFolder:
    """An output folder claimed for one command, its files built whole and moved in at the end.

    ``with OutputFolder(out_dir, names, force) as folder:`` checks the folder
    (:func:`check_out_dir`), creates it if absent and locks it (``flock``), so
    that a second swreg run on the same folder fails at once; ``folder[name]``
    is where to build each file, in a hidden staging folder ``.swreg-*``.

    When the block ends normally and every file was built:

    * a folder this run created is replaced by the staging folder (built
      beside it) with one rename: the output appears whole or not at all;
    * an existing folder (``--force``, or ``export`` into a folder with other
      files) keeps its identity (its inode: a shell or an editor in it, its
      mode and ACLs): the staging folder is inside it, each file is moved in
      by one rename after the file it replaces was linked aside, and if a
      rename fails every file moved so far is put back.

    On an error, Ctrl-C or SIGTERM nothing is moved, the staging folder is
    removed, and so is ``out_dir`` if this run created it.
    """

    def __init__(self, out_dir, names, force=False, empty=True):
        self.path = check_out_dir(out_dir, force, names, empty)
        self.names, self.force, self.empty = tuple(names), force, empty
        self._created, self._fd, self._stage = [], None, None

    def __getitem__(self, name):
        if name not in self.names:
            raise OutputError(f"{name} is not one of the outputs of {self.path}")
        return self._stage / name

    def _claim(self):
        try:
            _make_folders(self.path, self._created)
            self._fd = os.open(self.path, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
        except OSError as exc:
            raise _os_error(self.path, exc) from None
        try:
            import fcntl

            fcntl.flock(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except ImportError:  # no flock (Windows): the folder is not locked
            pass
        except OSError:
            raise OutputError(f"output folder {self.path} is in use by another swreg run; wait for it to end "
                              "or choose another folder") from None
        check_out_dir(self.path, self.force, self.names, self.empty)  # again, now that the folder is ours

    @property
    def _swap(self):
        return self.path in self._created

    def __enter__(self):
        try:
            self._claim()
            where = self.path.absolute().parent if self._swap else self.path
            self._stage = Path(tempfile.mkdtemp(prefix=f".swreg-{self.path.name}-", dir=where))
            # mkdtemp gives 0700; the swapped-in folder gets the mode mkdir gave the folder (0777 & ~umask)
            os.chmod(self._stage, stat.S_IMODE(self.path.stat().st_mode))
        except BaseException:
            self._release(failed=True)
            raise
        return self

    def __exit__(self, exc_type, exc, tb):
        try:
            if exc_type is None:
                self.commit()
            elif self._stage is not None:
                self._rename_error(exc)
        except BaseException:
            exc_type = exc_type or True
            raise
        finally:
            self._release(failed=exc_type is not None)
        return False

    def _rename_error(self, exc):
        """Re-raise an error that names the staging folder (disk full, ...) with the output folder's name."""
        stage, final = str(self._stage), str(self.path)
        if isinstance(exc, OSError):
            name = str(exc.filename or "")
            raise _os_error(name.replace(stage, final) if name.startswith(stage) else self.path, exc) from None
        if isinstance(exc, SwregError) and stage in str(exc):
            try:
                renamed = type(exc)(str(exc).replace(stage, final))
            except TypeError:  # an error class with other constructor arguments: kept as it is
                return
            raise renamed from None

    def commit(self):
        """Move the built files in (see the class notes); all of them or none."""
        missing = [name for name in self.names if not (self._stage / name).is_file()]
        if missing:
            raise OutputError(f"not written: {', '.join(str(self.path / n) for n in missing)}")
        for name in self.names:
            os.chmod(self._stage / name, file_mode())
        try:
            if self._swap:
                os.rename(self._stage, self.path)  # replaces the empty folder this run created
                self._stage = None
            else:
                self._move_each()
        except OSError as exc:
            raise _os_error(self.path, exc) from None
        self._created = []

    def _move_each(self):
        done = []  # (target, backup or None)
        try:
            for name in self.names:
                target, backup = self.path / name, self._stage / f".old-{name}"
                if target.exists():
                    try:
                        os.link(target, backup)
                    except OSError:  # no hard links here: a copy
                        shutil.copy2(target, backup)
                else:
                    backup = None
                os.replace(self._stage / name, target)
                done.append((target, backup))
        except OSError:
            for target, backup in reversed(done):  # put back what was there
                with contextlib.suppress(OSError):
                    os.replace(backup, target) if backup is not None else os.remove(target)
            raise

    def _release(self, failed=False):
        if self._stage is not None:
            shutil.rmtree(self._stage, ignore_errors=True)
            self._stage = None
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None
        if failed:
            for folder in reversed(self._created):
                with contextlib.suppress(OSError):
                    folder.rmdir()
        self._created = []
