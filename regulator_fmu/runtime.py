"""Run-time helpers shared by synthesis and verification: BLAS threads and progress reports."""

import os
import time
from contextlib import contextmanager

__all__ = ["blas_threads", "Progress"]


def blas_thread_limit():
    """``SWREG_BLAS_THREADS`` as an int (1 when unset); :class:`~plant_fmu.errors.ConfigError` unless it is an
    integer >= 0."""
    from plant_fmu.errors import ConfigError

    want = os.environ.get("SWREG_BLAS_THREADS", "").strip() or "1"
    try:
        limit = int(want)
    except ValueError:
        limit = -1
    if limit < 0:
        raise ConfigError(f"SWREG_BLAS_THREADS must be a number of threads (0 leaves BLAS alone); got {want!r}")
    return limit


@contextmanager
def blas_threads():
    """Limit BLAS to one thread for the duration (``SWREG_BLAS_THREADS=N`` asks for N; ``0`` leaves BLAS alone).

    On a loaded machine two OpenBLAS threads made a 208 x 120 least-squares
    700 times slower than one; the matrices here are small enough that one
    thread is never much slower.
    """
    limit = blas_thread_limit()
    if limit <= 0:
        yield
        return
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=limit, user_api="blas"):
        yield


class Progress:
    """Call ``callback(phase, elapsed_seconds)`` at the start of each phase (no-op without a callback)."""

    def __init__(self, callback=None, start=None):
        self.callback = callback
        self.start = time.perf_counter() if start is None else start

    def __call__(self, phase):
        if self.callback is not None:
            self.callback(phase, time.perf_counter() - self.start)

    def elapsed(self):
        return time.perf_counter() - self.start
