"""Running swreg's FMUs in OSP libcosim (libcosimpy), an engine with its own C++ FMI loader.

libcosim's fixed-step algorithm reads every output right after a step and
transfers it before the next one; the value an output has at ``t_k`` is read
while the FMU's inputs still hold the values of step ``k-1``.  For swreg's
FMUs, whose outputs use the current ``sigma`` (the paper's semantics), this
means: at a switching instant ``k`` the regulator's ``u(k)`` reaches the plant
computed with the previous mode, ``u(k) = L_σ(k-1) x_r(k) + K_σ(k-1) e(k-1)``,
and the plant's ``e(k)`` with ``C_σ(k-1)``, ``Eg_σ(k-1)``; the new ``σ(k)``
arrives in the same transfer and governs the step from ``t_k``.  Between
switches both engines agree exactly.  :func:`libcosim_transfer_model` (an
alias of :func:`cosim.reference.couplings.jacobi_transfer_model`) is a plain numpy model
of that transfer, used to check libcosim.

libcosimpy is an optional dependency (``pip install "swreg[interop]"``).
"""

import numpy as np

from plant_fmu.errors import SimulationError
from plant_fmu.fmi.interface import groups_of

from cosim.results import Results
from cosim.reference.couplings import jacobi_transfer_model as libcosim_transfer_model

__all__ = ["libcosim_transfer_model", "run_ssp_libcosim", "run_fmus_libcosim", "libcosim_available"]


def libcosim_available():
    """True when libcosimpy can be imported."""
    try:
        import libcosimpy.CosimExecution  # noqa: F401
    except ImportError:
        return False
    return True


def _require():
    if not libcosim_available():
        raise SimulationError("the libcosim engine needs libcosimpy: pip install 'swreg[interop]'")
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level

    log_output_level(CosimLogLevel.WARNING)  # libcosim's default prints every FMI call


def _fmi_versions_in(path):
    """``{name: fmiVersion}`` of an FMU file, or of every FMU inside an SSP file."""
    import io
    import zipfile

    from plant_fmu.fmi.describe import describe_fmu

    path = str(path)
    if path.endswith(".ssp"):
        out = {}
        with zipfile.ZipFile(path) as z:
            for name in z.namelist():
                if name.endswith(".fmu"):
                    out[name] = describe_fmu(io.BytesIO(z.read(name))).fmi_version
        return out
    return {path: describe_fmu(path).fmi_version}


def _refuse_fmi3(*paths):
    """libcosim (libcosimpy 0.0.6) loads FMI 1.0 and 2.0 FMUs only; on an FMI 3.0 FMU its slave creation
    fails and libcosimpy then crashes the process, so refuse them before libcosim sees them."""
    for path in paths:
        for name, version in _fmi_versions_in(path).items():
            if version not in ("1.0", "2.0"):
                raise SimulationError(f"libcosim runs FMI 1.0 and 2.0 FMUs only; {name} is an FMI {version} FMU "
                                      "(export with --fmi-version 2 for libcosim)")


def _collect(ex, samples, p, m):
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimObserver import CosimObserver

    obs = CosimObserver.create_time_series(buffer_size=samples + 8)
    ex.add_observer(obs)
    idx = {name: ex.slave_index_from_instance_name(name) for name in ("plant", "regulator", "switching")}
    refs = {name: {v.name.decode(): v.reference for v in ex.slave_variables(i)} for name, i in idx.items()}
    groups = {name: groups_of(r) for name, r in refs.items()}
    series = [("plant", var, CosimVariableType.REAL) for g in ("e", "y", "r") for var in groups["plant"][g]]
    series += [("regulator", var, CosimVariableType.REAL) for var in groups["regulator"]["u"]]
    series += [("switching", "sigma", CosimVariableType.INTEGER)]
    for slave, var, typ in series:
        obs.start_time_series(idx[slave], refs[slave][var], typ)
    ex.step(samples)  # the series records the values at t_k before step k: K steps give t_0 .. t_{K-1}
    cols = []
    for slave, var, typ in series:
        getter = obs.time_series_integer_samples if typ == CosimVariableType.INTEGER else \
            obs.time_series_real_samples
        # ask for one more than needed: libcosimpy returns at most sample_count - 1 samples
        times, steps, values = getter(idx[slave], refs[slave][var], from_step=0, sample_count=samples + 1)
        times, steps, values = times[:samples], steps[:samples], values[:samples]
        if len(values) != samples or list(steps) != list(range(samples)):
            raise SimulationError(f"libcosim returned {len(values)} samples of {slave}.{var}; expected {samples}")
        cols.append(np.array(values, dtype=float))
        time = np.array(times, dtype=float) * 1e-9
    data = np.column_stack(cols)
    return Results(time=time, sigma=data[:, -1].astype(int), e=data[:, :p], y=data[:, p:2 * p],
                   r=data[:, 2 * p:3 * p], u=data[:, 3 * p:3 * p + m])


def run_ssp_libcosim(ssp_path, samples, p, m, step=None):
    """Run ``system.ssp`` in libcosim for ``samples`` samples (``t_0 .. t_{K-1}``).

    Parameters
    ----------
    ssp_path : path
        An SSP written by swreg (components ``switching``, ``plant``, ``regulator``).
    samples : int
    p, m : int
        Error components and plant inputs.
    step : float, optional
        Step size in seconds; the SSP's default experiment annotation otherwise.
    """
    _require()
    _refuse_fmi3(ssp_path)
    from libcosimpy.CosimExecution import CosimExecution

    step_ns = None if step is None else int(round(step * 1e9))
    ex = CosimExecution.from_ssp_file(str(ssp_path), step_ns) if step_ns else \
        CosimExecution.from_ssp_file(str(ssp_path))
    return _collect(ex, samples, p, m)


def _connect_integer(ex, out_slave, out_ref, in_slave, in_ref):
    try:
        status = ex.connect_integer_variables(out_slave, out_ref, in_slave, in_ref)
    except AttributeError:
        # libcosimpy 0.0.6: connect_integer_variables calls a private wrapper by a wrong name
        # (__connect_integer_variables instead of __connect_int_variables); call the wrapper itself
        status = ex._CosimExecution__connect_int_variables(ex._CosimExecution__ptr, out_slave, out_ref, in_slave,
                                                             in_ref)
    if status not in (0, None):
        raise SimulationError(f"libcosim could not connect integer variables ({status})")


def run_fmus_libcosim(plant_fmu, regulator_fmu, switching_fmu, samples, step, p, m, x0=None, xg0=None, xr0=None):
    """Wire the three FMUs one by one in libcosim (no SSP) and run ``samples`` samples."""
    _require()
    _refuse_fmi3(plant_fmu, regulator_fmu, switching_fmu)
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimSlave import CosimLocalSlave

    step_ns = int(round(step * 1e9))
    ex = CosimExecution.from_step_size(step_ns)
    idx = {}
    for name, path in (("switching", switching_fmu), ("plant", plant_fmu), ("regulator", regulator_fmu)):
        idx[name] = ex.add_local_slave(CosimLocalSlave(fmu_path=str(path), instance_name=name))
    refs = {name: {v.name.decode(): v.reference for v in ex.slave_variables(i)} for name, i in idx.items()}

    def connect_real(a, av, b, bv):
        ex.connect_real_variables(idx[a], refs[a][av], idx[b], refs[b][bv])

    for target in ("plant", "regulator"):
        _connect_integer(ex, idx["switching"], refs["switching"]["sigma"], idx[target], refs[target]["sigma"])
    groups = {name: groups_of(r) for name, r in refs.items()}
    for a, b, group in (("plant", "regulator", "e"), ("regulator", "plant", "u")):
        for var in groups[a][group]:
            connect_real(a, var, b, var)
    for slave, prefix, values in (("plant", "x0", x0), ("plant", "xg0", xg0), ("regulator", "xr0", xr0)):
        if values is None:
            continue
        names = groups[slave].get(prefix, [])
        values = np.asarray(values, dtype=float).ravel()
        if len(values) != len(names):
            raise SimulationError(f"{prefix} has {len(values)} entries; the {slave} FMU expects {len(names)}")
        for var, v in zip(names, values):
            ex.real_initial_value(idx[slave], refs[slave][var], float(v))
    return _collect(ex, samples, p, m)
