"""Switching signals: every accepted form of σ turned into one per-sample array, with precise messages.

Accepted forms (:func:`as_sigma`):

* a sequence or integer array of modes, one per sample: ``[1, 1, 2, ...]``;
* ``{"per_sample": [...]}`` (optionally with ``"rule"``, a note, and
  ``"samples"``, the expected length);
* ``{"schedule": [[k0, mode], [k1, mode], ...], "samples": K}``: first
  sample of each mode, strictly increasing from 0;
* the command-line text forms (:func:`parse_sigma_text`): ``"1,1,2"``,
  run lengths ``"1x30,2x40,1x30"`` or ``"schedule:0=1,30=2,70=1"`` (with
  ``samples``).

Before a signal is expanded its length is checked against the memory the
machine has (:func:`check_samples`), so a typo such as ``--samples
1000000000`` is refused at once instead of ending in a ``MemoryError``.
"""

import numbers
import os
from pathlib import Path

import numpy as np

from .errors import FMUError, SpecError
from .validate import check_fields

__all__ = [
    "as_sigma",
    "available_memory",
    "check_samples",
    "check_sigma_modes",
    "fmu_mode_count",
    "memory_limits",
    "parse_sigma_text",
    "result_bytes",
    "schedule_to_sigma",
    "sigma_option",
]

_DICT_FIELDS = {"rule", "per_sample", "schedule", "samples"}
# fraction of the available memory one run may plan to use
MEMORY_FRACTION = 0.5
# bytes per sample a signal is sized with before its run is known: σ, time and a few result columns
SIGNAL_BYTES_PER_SAMPLE = 64


def _is_int(v):
    return isinstance(v, (numbers.Integral, np.integer)) and not isinstance(v, (bool, np.bool_))


def _read_int(path):
    try:
        text = Path(path).read_text().strip()
    except OSError:
        return None
    return int(text) if text.isdigit() else None


def _free_ram():
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (AttributeError, OSError, ValueError):
        return None


def _address_space_left():
    """``RLIMIT_AS`` (``ulimit -v``) minus this process's address space (``VmSize``), or ``None``."""
    try:
        import resource

        limit = resource.getrlimit(resource.RLIMIT_AS)[0]
    except (ImportError, OSError, ValueError):
        return None
    if limit == resource.RLIM_INFINITY or limit < 0:
        return None
    used = 0
    try:
        with open("/proc/self/status") as fh:
            used = next((int(line.split()[1]) * 1024 for line in fh if line.startswith("VmSize:")), 0)
    except (OSError, ValueError, IndexError):
        pass
    return max(limit - used, 0)


def _cgroup_left(proc_cgroup="/proc/self/cgroup", root="/sys/fs/cgroup"):
    """The tightest cgroup memory limit minus its usage (cgroup v2 ``memory.max``, v1 ``memory.limit_in_bytes``)."""
    try:
        lines = Path(proc_cgroup).read_text().splitlines()
    except OSError:
        return None
    best = None
    for line in lines:
        parts = line.split(":", 2)
        if len(parts) != 3:
            continue
        v2 = parts[0] == "0" and parts[1] == ""
        if not v2 and "memory" not in parts[1].split(","):
            continue
        base = Path(root) if v2 else Path(root) / "memory"
        files = ("memory.max", "memory.current") if v2 else ("memory.limit_in_bytes", "memory.usage_in_bytes")
        rel = Path(parts[2].lstrip("/"))
        for folder in {base / rel, *(base / parent for parent in rel.parents)}:  # the group, its ancestors, the root
            limit, usage = _read_int(folder / files[0]), _read_int(folder / files[1])
            if limit is not None and limit < 1 << 60:  # "max" or the v1 "no limit" value: none
                left = max(limit - (usage or 0), 0)
                best = left if best is None else min(best, left)
    return best


def memory_limits():
    """The bytes a new allocation may take under each limit that applies: a dict, tightest first.

    Keys: ``"free memory"`` (``MemAvailable``), ``"ulimit -v"`` (``RLIMIT_AS``
    minus the address space in use) and ``"cgroup limit"`` (cgroup v2
    ``memory.max`` or v1 ``memory.limit_in_bytes``, minus the usage), each
    present only when known.
    """
    found = {"free memory": _free_ram(), "ulimit -v": _address_space_left(), "cgroup limit": _cgroup_left()}
    return dict(sorted(((k, v) for k, v in found.items() if v is not None), key=lambda kv: kv[1]))


def available_memory():
    """Bytes a new allocation may take: the tightest of free memory, ``ulimit -v`` and the cgroup limit
    (:func:`memory_limits`), or ``None`` when none is known."""
    limits = memory_limits()
    return next(iter(limits.values()), None)


def result_bytes(samples, p, m, copies=3):
    """Estimated bytes of the results of a run of ``samples`` samples with ``p`` errors and ``m`` inputs.

    One row holds time, σ, ``e``, ``y``, ``r`` and ``u`` (``2 + 3p + m``
    numbers of 8 bytes); ``copies`` counts the arrays alive at once (the run,
    its reference or structured copy, the CSV rows).
    """
    return int(samples) * (2 + 3 * int(p) + int(m)) * 8 * int(copies)


def _gb(n):
    gb = n / 1e9
    return f"{gb:.2g} GB" if gb < 10 else f"{gb:,.0f} GB"


def check_samples(samples, bytes_per_sample=SIGNAL_BYTES_PER_SAMPLE, what="the switching signal and its results",
                  memory=None):
    """Refuse a number of samples whose arrays would not fit in memory.

    Parameters
    ----------
    samples : int
        Number of samples (positive).
    bytes_per_sample : int
        Bytes planned per sample: :data:`SIGNAL_BYTES_PER_SAMPLE` (σ, time and
        a few result columns) for a signal whose run is not known yet, else
        ``result_bytes(1, p, m)``.
    what : str
        What is being sized, for the message.
    memory : int, optional
        Available bytes; :func:`available_memory` by default.

    Raises
    ------
    SpecError
        ``samples`` is not a positive integer, or ``samples * bytes_per_sample``
        exceeds half the available memory.
    """
    if not _is_int(samples) or samples < 1:
        raise SpecError(f"number of samples must be a positive integer; got {samples!r}")
    memory = available_memory() if memory is None else memory
    need = int(samples) * int(bytes_per_sample)
    if memory is not None and need > MEMORY_FRACTION * memory:
        raise SpecError(f"{samples} samples need about {_gb(need)} of memory for {what}; this machine has "
                        f"{_gb(memory)} available: use fewer samples")
    return int(samples)


def check_sigma_modes(sigma, n_modes, where=""):
    """Raise :class:`SpecError` unless every mode of ``sigma`` lies in ``1..n_modes``; return ``sigma``."""
    if n_modes is not None:
        bad = np.flatnonzero((sigma < 1) | (sigma > n_modes))
        if bad.size:
            k = int(bad[0])
            raise SpecError(
                f"sigma at sample {k} is {int(sigma[k])}, outside the modes 1..{n_modes}{where}"
                + (f" ({bad.size} samples out of range)" if bad.size > 1 else "")
            )
    return sigma


def schedule_to_sigma(schedule, samples, n_modes=None):
    """Expand a schedule ``[[first_sample, mode], ...]`` to a per-sample signal.

    Parameters
    ----------
    schedule : sequence of (int, int)
        Switching instants (sample indices, the first must be 0) and the mode
        active from there on; instants strictly increasing.
    samples : int
        Length of the result.
    n_modes : int, optional
        When given, modes are checked to lie in ``1..n_modes``.

    Returns
    -------
    ndarray of int, shape (samples,)
    """
    if not isinstance(schedule, (list, tuple)) or len(schedule) == 0:
        raise SpecError("sigma schedule must be a non-empty list of [first_sample, mode] pairs")
    if not _is_int(samples) or samples < 1:
        raise SpecError(f"number of samples must be a positive integer; got {samples!r}")
    prev = -1
    pairs = []
    for j, item in enumerate(schedule):
        if not isinstance(item, (list, tuple)) or len(item) != 2:
            raise SpecError(f"sigma schedule entry {j + 1} must be a pair [first_sample, mode]; got {item!r}")
        k, mode = item
        if not _is_int(k) or not _is_int(mode):
            raise SpecError(f"sigma schedule entry {j + 1} must hold two integers; got {item!r}")
        if j == 0 and k != 0:
            raise SpecError(f"sigma schedule must start at sample 0; its first entry starts at {k}")
        if k <= prev:
            raise SpecError(f"sigma schedule instants must increase; entry {j + 1} starts at {k} after {prev}")
        if k >= samples:
            raise SpecError(f"sigma schedule entry {j + 1} starts at sample {k}, past the last sample {samples - 1}")
        pairs.append((int(k), int(mode)))
        prev = k
    check_samples(samples)
    out = np.empty(int(samples), dtype=int)
    for j, (k, mode) in enumerate(pairs):
        end = pairs[j + 1][0] if j + 1 < len(pairs) else samples
        out[k:end] = mode
    return check_sigma_modes(out, n_modes)


def _per_sample(value, where):
    if isinstance(value, np.ndarray):
        if value.ndim != 1 or value.size == 0:
            raise SpecError(f"{where} must be a non-empty list of mode numbers, one per sample")
        if value.dtype.kind in "iu":
            return value.astype(int)
        value = value.tolist()
    if not isinstance(value, (list, tuple)) or len(value) == 0:
        raise SpecError(f"{where} must be a non-empty list of mode numbers, one per sample")
    for k, v in enumerate(value):
        if not _is_int(v):
            raise SpecError(f"{where} at sample {k} must be an integer mode number; got {v!r}")
    check_samples(len(value))
    return np.asarray(value, dtype=int)


def as_sigma(value, n_modes=None, samples=None, where="sigma", samples_name="samples"):
    """Turn any accepted form of a switching signal into a per-sample array (see the module docstring).

    Parameters
    ----------
    value : sequence of int, ndarray, dict or str
        The signal.
    n_modes : int, optional
        Number of modes, to check the range ``1..n_modes``.
    samples : int, optional
        Expected length; required for a schedule unless the dict has ``"samples"``.
    where : str
        The signal's name in messages (``"sigma"``, ``"experiment.sigma"``).
    samples_name : str
        Name of the length in messages (``"samples"``, ``"--samples"``,
        ``"experiment.samples"``).

    Returns
    -------
    ndarray of int, shape (K,)
        A new array.

    Raises
    ------
    SpecError
        With a message naming the form, the sample and the value at fault.
    """
    if samples is not None and (not _is_int(samples) or samples < 1):
        raise SpecError(f"{samples_name} must be a positive integer; got {samples!r}")
    if isinstance(value, str):
        return parse_sigma_text(value, samples, n_modes, samples_name=samples_name)
    if isinstance(value, dict):
        check_fields(value, _DICT_FIELDS, where)
        if "samples" in value:
            own = value["samples"]
            if not _is_int(own) or own < 1:
                raise SpecError(f"{where} 'samples' must be a positive integer; got {own!r}")
            if samples is not None and own != samples:
                raise SpecError(f"{where} has 'samples' {own}; {samples_name} is {samples}")
            samples = int(own)
        if "per_sample" in value and "schedule" in value:
            raise SpecError(f"{where} has both 'per_sample' and 'schedule'; give one")
        if "schedule" in value:
            if samples is None:
                raise SpecError(f"{where} 'schedule' needs {samples_name}")
            return schedule_to_sigma(value["schedule"], samples, n_modes)
        if "per_sample" not in value:
            raise SpecError(f"{where} must have 'per_sample' or 'schedule'")
        value = value["per_sample"]
    sigma = _per_sample(value, where)
    if samples is not None and sigma.shape[0] != samples:
        raise SpecError(f"{where} has {sigma.shape[0]} samples; {samples_name} is {samples}")
    return check_sigma_modes(sigma, n_modes)


def _text_int(text, what, full):
    text = text.strip()
    try:
        return int(text)
    except ValueError:
        raise SpecError(f"cannot read the switching signal {full!r}: {what} {text!r} is not an integer") from None


def parse_sigma_text(text, samples=None, n_modes=None, samples_name="--samples"):
    """Parse the command-line forms ``1,1,2``, ``1x30,2x40`` and ``schedule:0=1,30=2`` (needs ``samples``).

    Returns
    -------
    ndarray of int

    Raises
    ------
    SpecError
        Empty text, an unreadable item (named), a schedule without
        ``samples``, a length that differs from ``samples``, or any schedule
        or mode error (with its own precise message).
    """
    if not isinstance(text, str):
        raise SpecError(f"switching signal text must be a string; got {type(text).__name__}")
    if samples is not None and (not _is_int(samples) or samples < 1):
        raise SpecError(f"{samples_name} must be a positive integer; got {samples!r}")
    full = text
    text = text.strip()
    if not text:
        raise SpecError("the switching signal is empty; give modes such as 1,1,2 or 1x30,2x70")
    if text.startswith("schedule:"):
        if samples is None:
            raise SpecError(f"a sigma schedule needs {samples_name}")
        pairs = []
        for item in text[len("schedule:"):].split(","):
            if item.count("=") != 1:
                raise SpecError(f"cannot read the switching signal {full!r}: schedule entry {item.strip()!r} "
                                "is not first_sample=mode")
            k, mode = item.split("=")
            pairs.append([_text_int(k, "first sample", full), _text_int(mode, "mode", full)])
        return schedule_to_sigma(pairs, samples, n_modes)
    runs = []
    total = 0
    for item in text.split(","):
        item = item.strip()
        if not item:
            raise SpecError(f"cannot read the switching signal {full!r}: empty item between commas")
        if "x" in item:
            if item.count("x") != 1:
                raise SpecError(f"cannot read the switching signal {full!r}: {item!r} is not MODExCOUNT")
            mode, count = item.split("x")
            mode, count = _text_int(mode, "mode", full), _text_int(count, "count", full)
            if count < 1:
                raise SpecError(f"cannot read the switching signal {full!r}: count in {item!r} must be positive")
        else:
            mode, count = _text_int(item, "mode", full), 1
        runs.append((mode, count))
        total += count
    check_samples(total)
    if samples is not None and total != samples:
        raise SpecError(f"the switching signal has {total} samples; {samples_name} is {samples}")
    out = np.repeat(np.array([m for m, _ in runs], dtype=int), [c for _, c in runs])
    return check_sigma_modes(out, n_modes)


def sigma_option(text, samples=None, n_modes=None):
    """The command line's ``--sigma``/``--samples`` pair as an array; ``None`` without ``--sigma``.

    ``--samples`` alone and an empty ``--sigma`` are refused (:class:`SpecError`).
    """
    if text is None:
        if samples is not None:
            raise SpecError("--samples needs --sigma (a schedule, or a per-sample signal to check)")
        return None
    if not text.strip():
        raise SpecError("--sigma is empty; give modes such as 1,1,2, 1x30,2x70 or schedule:0=1,30=2")
    return parse_sigma_text(text, samples, n_modes)


def fmu_mode_count(path):
    """The number of modes ``N`` of a plant or regulator FMU (its ``sigma`` accepts ``1..N``), or ``None``.

    Read from the declared ``max`` of the Integer input ``sigma`` (swreg's
    FMUs of either backend declare ``min="0" max="N"``).
    """
    from .fmi.describe import describe_fmu

    try:
        return describe_fmu(path).n_modes
    except FMUError:
        return None
