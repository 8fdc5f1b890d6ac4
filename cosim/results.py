"""Simulation results: one row per sample, as arrays and CSV."""

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from plant_fmu.errors import SimulationError

__all__ = ["Results", "grid_time_text", "read_csv"]


def grid_time_text(t):
    """A time ``t0 + k h`` as text, rounded to 15 significant digits (``0.3`` for ``3 * 0.1``).

    Floating-point products such as ``3 * 0.1 = 0.30000000000000004`` carry
    noise in the 17th digit; 15 digits remove it and keep every time of a
    grid with up to 15 significant digits exact.
    """
    return repr(float(f"{float(t):.15g}"))


@dataclass(frozen=True, eq=False)
class Results:
    """Closed-loop signals at the samples ``t_k = t0 + k T_s``.

    Attributes
    ----------
    time : ndarray (K,)
    sigma : ndarray of int (K,)
    e, y, r : ndarray (K, p)
        Error (reference minus output), output ``C x``, reference ``Eg xg``.
    u : ndarray (K, m)
        Plant input.
    """

    time: np.ndarray
    sigma: np.ndarray
    e: np.ndarray
    y: np.ndarray
    r: np.ndarray
    u: np.ndarray

    @property
    def columns(self):
        """Column names ``time, sigma, e[1].., y[1].., r[1].., u[1]..``."""
        p, m = self.e.shape[1], self.u.shape[1]
        return (["time", "sigma"] + [f"e[{j}]" for j in range(1, p + 1)] + [f"y[{j}]" for j in range(1, p + 1)]
                + [f"r[{j}]" for j in range(1, p + 1)] + [f"u[{j}]" for j in range(1, m + 1)])

    def __len__(self):
        return int(self.time.shape[0])

    def to_csv(self, path, overwrite=False):
        """Write the results as CSV: a header row, then one row per sample.

        Values are written at full precision (shortest round-trip form); the
        times ``t_k = t0 + k h`` are written rounded to 15 significant digits,
        so a time on the sampling grid prints as such (``0.3``, not
        ``0.30000000000000004``).  The file is written atomically (see
        :mod:`plant_fmu.files`) and rows are formatted in chunks; an existing
        file is kept unless ``overwrite``.
        """
        from plant_fmu.files import atomic_write

        return atomic_write(path, self._write_csv, force=overwrite)

    def _write_csv(self, path, chunk=10000):
        p, m = self.e.shape[1], self.u.shape[1]
        with Path(path).open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(self.columns)
            for start in range(0, len(self), chunk):
                stop = min(start + chunk, len(self))
                values = np.hstack([self.e[start:stop], self.y[start:stop], self.r[start:stop],
                                    self.u[start:stop]]).reshape(stop - start, 3 * p + m).tolist()
                times = [grid_time_text(t) for t in self.time[start:stop].tolist()]
                sigmas = [int(s) for s in self.sigma[start:stop].tolist()]
                w.writerows([t, s] + [repr(v) for v in row] for t, s, row in zip(times, sigmas, values))

    def max_abs_difference(self, other):
        """Largest absolute difference of ``e``, ``y``, ``r``, ``u`` between two runs of equal length."""
        if len(self) != len(other) or self.e.shape != other.e.shape or self.u.shape != other.u.shape:
            raise SimulationError(f"results of different shapes cannot be compared ({len(self)} vs {len(other)} rows)")
        if np.any(self.sigma != other.sigma):
            raise SimulationError("results with different switching signals cannot be compared")
        return float(max(np.max(np.abs(getattr(self, k) - getattr(other, k))) for k in ("e", "y", "r", "u")))


def read_csv(path):
    """Read a results CSV written by :meth:`Results.to_csv`."""
    path = Path(path)
    with path.open() as fh:
        rows = list(csv.reader(fh))
    if not rows:
        raise SimulationError(f"{path} is empty")
    header, data = rows[0], np.array(rows[1:], dtype=float)
    idx = {c: k for k, c in enumerate(header)}
    p = sum(1 for c in header if c.startswith("e["))
    m = sum(1 for c in header if c.startswith("u["))

    def block(prefix, count):
        return data[:, [idx[f"{prefix}[{j}]"] for j in range(1, count + 1)]].reshape(len(data), count)

    return Results(time=data[:, idx["time"]], sigma=data[:, idx["sigma"]].astype(int), e=block("e", p),
                   y=block("y", p), r=block("r", p), u=block("u", m))
