"""The regulator design: per-mode ``(N_i, M_i, L_i, K_i)`` and how it was obtained.

The regulator is

    x_r(t+1) = N_i x_r(t) + M_i e(t),    u(t) = L_i x_r(t) + K_i e(t),   i = sigma(t).

Design files are JSON (schema in the README): ``sampling_time_s`` and
``modes`` keyed ``"1"`` .. ``"N"``, each with ``N``, ``M``, ``L``, ``K``
(nested lists, rows first) are required; ``F_e``, ``G_e``, ``F_x``,
``Gamma`` per mode and ``Pi``, ``certificates``, ``spec``, ``report``,
``notes`` at the top level are optional provenance.
"""

import copy
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from plant_fmu.validate import MAX_ENTRY, as_matrix, as_vector, bounded, check_fields, positive_number, where_text
from plant_fmu.errors import DesignError, SpecError, SpecTypeError
from plant_fmu.spec import spec_from_dict

__all__ = ["MAX_ENTRY", "Design", "load_design", "design_from_dict"]

FORMAT = "swreg-design"
FORMAT_VERSION = 1
_TOP = {"format", "version", "sampling_time_s", "modes", "Pi", "certificates", "spec", "report", "notes"}
_MODE = {"N", "M", "L", "K", "F_e", "G_e", "F_x", "Gamma"}



@dataclass(frozen=True, eq=False)
class Design:
    """A switching regulator, optionally with the synthesis data behind it.

    Attributes
    ----------
    N, M, L, K : tuple of ndarray
        Per mode (index ``i - 1`` for mode ``i``): ``N_i`` (nr x nr),
        ``M_i`` (nr x p), ``L_i`` (m x nr), ``K_i`` (m x p).
    sampling_time : float
        Seconds per sample.
    F_e, G_e, F_x, Gamma : tuple of ndarray or None
        Friends of ``V``, output injections, plant state feedbacks and the
        ``Γ_i`` of the regulator equations (synthesized designs only).
    Pi : ndarray or None
        The common ``Π`` of the regulator equations.
    certificates : dict or None
        Lyapunov matrices and rates of the LMIs (``P_feedback``, ``S_observer``,
        ``rate_feedback``, ``rate_observer``, ...), as nested lists / floats.
    spec : SwitchingSystem or None
        The spec the design was made for.
    report : dict or None
        The solvability report in JSON form.
    notes : tuple of str
        Fallbacks and remarks from the synthesis.
    """

    N: tuple
    M: tuple
    L: tuple
    K: tuple
    sampling_time: float
    F_e: tuple = None
    G_e: tuple = None
    F_x: tuple = None
    Gamma: tuple = None
    Pi: np.ndarray = None
    certificates: dict = None
    spec: object = None
    report: dict = None
    notes: tuple = ()

    @property
    def n_modes(self):
        return len(self.N)

    @property
    def nr(self):
        """Regulator states."""
        return self.N[0].shape[0]

    @property
    def m(self):
        """Regulator outputs (plant inputs)."""
        return self.L[0].shape[0]

    @property
    def p(self):
        """Regulator inputs (error components)."""
        return self.M[0].shape[1]

    def check_against(self, spec):
        """Raise :class:`DesignError` unless the design's sizes fit ``spec``."""
        if spec.n_modes != self.n_modes:
            raise DesignError(f"the design has {self.n_modes} modes; the spec has {spec.n_modes}")
        if spec.p != self.p:
            raise DesignError(f"matrix M of mode 1 has {self.p} columns; expected {spec.p} (error components of the spec)")
        if spec.m != self.m:
            raise DesignError(f"matrix L of mode 1 has {self.m} rows; expected {spec.m} (plant inputs of the spec)")
        if abs(spec.sampling_time - self.sampling_time) > 1e-12 * max(1.0, spec.sampling_time):
            raise DesignError(f"the design's sampling time {self.sampling_time:g} s differs from the spec's "
                              f"{spec.sampling_time:g} s")

    def to_dict(self):
        """JSON form; :func:`design_from_dict` reads it back."""
        modes = {}
        for i in range(self.n_modes):
            d = {k: getattr(self, k)[i].tolist() for k in ("N", "M", "L", "K")}
            for k, attr in (("F_e", "F_e"), ("G_e", "G_e"), ("F_x", "F_x"), ("Gamma", "Gamma")):
                val = getattr(self, attr)
                if val is not None:
                    d[k] = val[i].tolist()
            modes[str(i + 1)] = d
        out = {"format": FORMAT, "version": FORMAT_VERSION, "sampling_time_s": self.sampling_time, "modes": modes}
        if self.Pi is not None:
            out["Pi"] = self.Pi.tolist()
        if self.certificates is not None:
            out["certificates"] = copy.deepcopy(self.certificates)
        if self.notes:
            out["notes"] = list(self.notes)
        if self.report is not None:
            out["report"] = copy.deepcopy(self.report)
        if self.spec is not None:
            out["spec"] = self.spec.to_dict()
        return out

    def save(self, path, overwrite=False):
        """Write the design as JSON, atomically; an existing file is kept unless ``overwrite``.

        Raises
        ------
        DesignError
            The file exists (and not ``overwrite``), or its folder is missing
            or not writable (``OutputError`` when writing itself fails).
        """
        from plant_fmu.files import atomic_write

        return atomic_write(path, json.dumps(self.to_dict(), indent=1), force=overwrite, error=DesignError)


def _per_mode(modes_d, key, n_modes, rows, cols, required):
    out = []
    for i in range(1, n_modes + 1):
        d = modes_d[str(i)]
        if key not in d:
            if required:
                raise DesignError(f"mode {i} of the design is missing matrix {key}")
            return None
        out.append(_bounded(as_matrix(d[key], key, mode=i, rows=rows, cols=cols, error=DesignError), key, i))
    return tuple(out)


def _bounded(arr, name, mode=None):
    """``arr``, or :class:`DesignError` when an entry exceeds :data:`MAX_ENTRY` in magnitude."""
    return bounded(arr, where_text(name, mode), DesignError)


def _check_certificates(cert, source):
    """``certificates``: an object of finite numbers and finite matrices (nested lists), or absent."""
    if cert is None:
        return None
    if not isinstance(cert, dict):
        raise DesignError(f"'certificates' in {source} must be a JSON object; got {type(cert).__name__}")
    for key, value in cert.items():
        name = f"{key} of the certificates"
        if isinstance(value, list) and value and isinstance(value[0], list):
            _bounded(as_matrix(value, name, error=DesignError), name)
        elif isinstance(value, (list, int, float)) and not isinstance(value, bool):
            _bounded(as_vector(value, name, error=DesignError).reshape(1, -1), name)
    return copy.deepcopy(cert)


def design_from_dict(d, *, source="design"):
    """Build and validate a :class:`Design` from its JSON form."""
    if not isinstance(d, dict):
        raise DesignError(f"{source} must be a JSON object; got {type(d).__name__}")
    check_fields(d, _TOP, source, DesignError)
    if d.get("format", FORMAT) != FORMAT:
        raise DesignError(f"{source} has format {d.get('format')!r}; expected {FORMAT!r}")
    if d.get("version", FORMAT_VERSION) != FORMAT_VERSION or isinstance(d.get("version"), bool):
        raise DesignError(f"{source} has version {d.get('version')!r}; this swreg reads version {FORMAT_VERSION} "
                          "design files")
    ts = d.get("sampling_time_s")
    if ts is None:
        raise DesignError(f"{source} is missing 'sampling_time_s'")
    ts = positive_number(ts, "sampling_time_s", DesignError, unit="seconds")
    modes_d = d.get("modes")
    if not isinstance(modes_d, dict) or not modes_d:
        raise DesignError(f"{source} needs 'modes': an object keyed \"1\"..\"N\" with N, M, L, K per mode")
    n_modes = len(modes_d)
    if sorted(modes_d) != sorted(str(i) for i in range(1, n_modes + 1)):
        raise DesignError(f"design modes must be keyed \"1\"..\"{n_modes}\"; got {', '.join(map(repr, modes_d))}")
    for i in range(1, n_modes + 1):
        md = modes_d[str(i)]
        if not isinstance(md, dict):
            raise DesignError(f"mode {i} of the design must be a JSON object")
        check_fields(md, _MODE, f"mode {i} of the design", DesignError)
    N1 = as_matrix(modes_d["1"].get("N"), "N", mode=1, error=DesignError) if "N" in modes_d["1"] else None
    if N1 is None:
        raise DesignError("mode 1 of the design is missing matrix N")
    nr = N1.shape[0]
    if N1.shape[1] != nr:
        raise DesignError(f"matrix N of mode 1 has {N1.shape[1]} columns; expected {nr} (N must be square)")
    M1 = as_matrix(modes_d["1"].get("M"), "M", mode=1, rows=nr, error=DesignError)
    L1 = as_matrix(modes_d["1"].get("L"), "L", mode=1, cols=nr, error=DesignError)
    p, m = M1.shape[1], L1.shape[0]
    N = _per_mode(modes_d, "N", n_modes, nr, nr, True)
    M = _per_mode(modes_d, "M", n_modes, nr, p, True)
    L = _per_mode(modes_d, "L", n_modes, m, nr, True)
    K = _per_mode(modes_d, "K", n_modes, m, p, True)
    spec = None
    if d.get("spec") is not None:
        try:
            spec = spec_from_dict(d["spec"], source=f"spec inside {source}")
        except (SpecError, SpecTypeError) as exc:
            raise DesignError(str(exc)) from None
    n = spec.n if spec is not None else None
    ng = spec.ng if spec is not None else None
    F_e = _per_mode(modes_d, "F_e", n_modes, m, nr, False)
    G_e = _per_mode(modes_d, "G_e", n_modes, nr, p, False)
    F_x = _per_mode(modes_d, "F_x", n_modes, m, n, False)
    Gamma = _per_mode(modes_d, "Gamma", n_modes, m, ng, False)
    Pi = _bounded(as_matrix(d["Pi"], "Pi", rows=n, cols=ng, error=DesignError), "Pi") if d.get("Pi") is not None \
        else None
    notes = d.get("notes", [])
    if not isinstance(notes, list) or not all(isinstance(x, str) for x in notes):
        raise DesignError("'notes' must be a list of strings")
    design = Design(N=N, M=M, L=L, K=K, sampling_time=float(ts), F_e=F_e, G_e=G_e, F_x=F_x, Gamma=Gamma, Pi=Pi,
                    certificates=_check_certificates(d.get("certificates"), source), spec=spec,
                    report=copy.deepcopy(d.get("report")), notes=tuple(notes))
    if spec is not None:
        design.check_against(spec)
    return design


def load_design(path):
    """Load a design file (see :func:`design_from_dict`)."""
    from plant_fmu.inputs import read_json

    path = Path(path)
    return design_from_dict(read_json(path, "design file", DesignError), source=f"design file {path.name}")
