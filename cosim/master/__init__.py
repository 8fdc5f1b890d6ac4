"""swreg's fmpy master: plant.fmu + regulator.fmu, FMI 2.0 or FMI 3.0, in the paper's loop or Jacobi.

:func:`cosimulate` is the documented entry point and doubles as a test
harness for any FMU pair with swreg's variable names.  It reads both FMUs'
descriptions, takes the instance class and the prepared loop of their
(FMI version, coupling) from :data:`cosim.master.loops.LOOPS` and runs one of
two couplings:

``coupling="exact"`` (default): the paper's loop
    At sample ``k`` (``t_k = t0 + k h``) ``sigma(k)`` goes to both FMUs,
    ``e(k)`` from the plant to the regulator, ``u(k)`` back to the plant, then
    both step from ``t_k`` by ``h``: the feedthrough ``sigma(k), e(k) -> u(k)``
    is resolved at the sample.

    - FMI 3.0: in Event Mode, where inputs may be set and outputs read in any
      order (FMI 3.0.2, 2.3 "State Machine and Semantics", "State: Event
      Mode": ``fmi3Get{VariableType}`` there "might trigger computations").
      The FMUs are instantiated with ``eventModeUsed = fmi3True``; after the
      exchange the master calls ``fmi3UpdateDiscreteStates`` (repeating the
      exchange while an FMU asks for another event iteration),
      ``fmi3EnterStepMode`` and steps both.
    - FMI 2.0: in the slaveInitialized state, by ``fmi2SetInteger(sigma)``,
      ``fmi2GetReal(e)``, ``fmi2SetReal(e)``, ``fmi2GetReal(u)``,
      ``fmi2SetReal(u)``, ``fmi2DoStep``.  **FMI 2.0 does not allow it**: no
      ``fmi2GetXXX`` may follow an ``fmi2SetXXX`` without an ``fmi2DoStep`` in
      between (FMI 2.0.5, 4.2.4).  swreg's FMUs answer such a read with the
      outputs of the inputs just set (they compute outputs on read), so the
      loop is exact with them; with other FMUs the master warns
      (:class:`ExactCouplingWarning`) and the result depends on the FMU.

``coupling="jacobi"``: the conforming order of libcosim
    Initial values are exchanged in Initialization Mode (where get and set may
    be interleaved); then each sample reads all outputs after the previous
    step, sets all inputs and steps both FMUs (FMI 3.0: ``eventModeUsed =
    fmi3False``, Step Mode only; no get after a set without a step in between,
    as 4.2 "State: Step Mode" requires).  A feedthrough reaches the other FMU
    one sample late: at a switching instant ``k`` the plant gets ``u(k)``
    computed with ``sigma(k-1)``.  Its numpy model is
    :func:`cosim.reference.couplings.jacobi_transfer_model`.

Instances and extracted folders are always freed, also on error.  The FMU
instances are :class:`~cosim.master.instance.FMI2Instance` and
:class:`~cosim.master.instance.FMI3Instance`, siblings on
:class:`~cosim.master.instance.Instance` with the same verbs.
"""

import warnings
from pathlib import Path

import numpy as np

from plant_fmu.errors import FMUError, SimulationError, debug_enabled
from plant_fmu.fmi.describe import describe_fmu, written_by_swreg
from plant_fmu.fmi.interface import PLANT_ROLE, REGULATOR_ROLE, SWITCHING_ROLE, groups_of
from plant_fmu.signals import as_sigma

from cosim.results import Results

from .instance import FMI2Instance, FMI3Instance, FMUInstance, Instance, instance_class
from .loops import LOOPS, Progress, _CallFailed, initial_exchange

__all__ = ["cosimulate", "switching_table", "COUPLINGS", "ExactCouplingWarning", "is_swreg_fmu", "indexed_count",
           "Instance", "FMI2Instance", "FMI3Instance", "FMUInstance"]

#: the couplings of :func:`cosimulate`
COUPLINGS = ("exact", "jacobi")

#: the initial states :func:`cosimulate` takes, and the FMU whose parameters they are
INITIAL_STATES = {"x0": "plant", "xg0": "plant", "xr0": "regulator"}


class ExactCouplingWarning(UserWarning):
    """``coupling="exact"`` on FMI 2.0 FMUs that swreg did not write.

    The exact FMI 2.0 loop reads outputs after setting inputs without a step in
    between, which FMI 2.0 does not allow; swreg's FMUs answer it, other FMUs
    may return stale values or refuse.
    """


def is_swreg_fmu(md):
    """True when swreg wrote the FMU: ``md`` is a path, an :class:`~plant_fmu.fmi.describe.FMUDescription`
    or fmpy's ModelDescription (see :func:`plant_fmu.fmi.describe.written_by_swreg`)."""
    if isinstance(md, (str, Path)):
        return describe_fmu(md).swreg
    if hasattr(md, "generation_tool"):
        return written_by_swreg(md.generation_tool, md.author)
    return written_by_swreg(md.generationTool, md.author)


def indexed_count(names, prefix):
    """How many of ``prefix[1]``, ``prefix[2]``, ... are among ``names`` (counting stops at the first gap)."""
    return len(groups_of(names).get(prefix, []))


def _params(inst, prefix, values):
    """``{prefix[1]: v1, ...}`` checked against the FMU's parameter count; empty when ``values`` is None."""
    if values is None:
        return {}
    values = np.asarray(values, dtype=float).ravel()
    count = inst.count(prefix)
    if values.shape[0] != count:
        raise SimulationError(f"{prefix} has {values.shape[0]} entries; {inst.path.name} expects {count}")
    if not np.all(np.isfinite(values)):
        raise SimulationError(f"{prefix} has a non-finite entry")
    return {f"{prefix}[{j + 1}]": v for j, v in enumerate(values)}


def _check_role(inst, role):
    """Raise unless the FMU has every group of ``role`` with the right causality; returns the group sizes."""
    groups = inst.groups
    for kind, names in (("input", role.inputs), ("output", role.outputs)):
        for g in names:
            if g not in groups or not groups[g]:
                raise SimulationError(f"{inst.path.name} does not have the {role.name} interface "
                                      f"({', '.join(role.inputs)} inputs, {', '.join(role.outputs)} outputs): "
                                      f"no variable {g if g == 'sigma' else g + '[1]'}")
            inst.expect(role.name, groups[g], kind)
    return {g: len(groups[g]) for g in role.inputs + role.outputs}


def _sampling_time(inst):
    return inst.get_real(["Ts"])[0] if "Ts" in inst.vr else None


def _coupling(plant, regulator, coupling, fmi_call_logger):
    """The :data:`LOOPS` entry for two described FMUs; warns when the loop leaves the standard with foreign FMUs."""
    if plant.fmi_version != regulator.fmi_version:
        raise SimulationError(f"the plant is an FMI {plant.fmi_version} FMU and the regulator an FMI "
                              f"{regulator.fmi_version} FMU; the master couples two FMUs of the same FMI version")
    instance_class(plant)  # a one-line error for FMI versions the master does not run
    entry = LOOPS[(plant.fmi_version, coupling)]
    if fmi_call_logger is not None and not entry.logs_calls:
        raise SimulationError("fmi_call_logger is supported for " + " and ".join(
            f"FMI {v} FMUs with coupling={c!r}" for (v, c), e in LOOPS.items() if e.logs_calls))
    foreign = [Path(d.path).name for d in (plant, regulator) if not d.swreg]
    if entry.outside_standard and foreign:
        warnings.warn(f"coupling={coupling!r} reads outputs after setting inputs without a step in between, "
                      f"which FMI {plant.fmi_version} does not allow (FMI 2.0.5, 4.2.4); swreg's FMUs answer it, but "
                      f"{' and '.join(foreign)} {'is' if len(foreign) == 1 else 'are'} not swreg's: the result "
                      f"depends on how {'it answers' if len(foreign) == 1 else 'they answer'} "
                      "(use coupling='jacobi' or FMI 3.0 FMUs)", ExactCouplingWarning, stacklevel=3)
    return entry


def _initial_states(states):
    unknown = sorted(set(states) - set(INITIAL_STATES))
    if unknown:
        raise SimulationError(f"unknown initial state {', '.join(unknown)}; expected {', '.join(INITIAL_STATES)}")
    return {who: {k: v for k, v in states.items() if INITIAL_STATES[k] == who} for who in ("plant", "regulator")}


def cosimulate(plant_fmu, regulator_fmu, sigma, *, t0=0.0, step=None, coupling="exact", progress=True,
               fmi_call_logger=None, **initial_states):
    """Co-simulate a plant FMU and a regulator FMU under a switching signal.

    Parameters
    ----------
    plant_fmu, regulator_fmu : path
        FMI 2.0 or FMI 3.0 co-simulation FMUs (both of the same version) with
        swreg's interface (:data:`plant_fmu.fmi.PLANT_ROLE`,
        :data:`plant_fmu.fmi.REGULATOR_ROLE`): the plant has inputs
        ``u[1..m]``, ``sigma`` and outputs ``e``, ``y``, ``r`` (``[1..p]``);
        the regulator has inputs ``e[1..p]``, ``sigma`` and outputs
        ``u[1..m]``.  Either backend, or FMUs of your own.
    sigma : sequence of int or dict
        Mode per sample, or ``{"schedule": [[k0, mode], ...], "samples": K}``.
    t0 : float
        Start time.
    step : float, optional
        Communication step; defaults to the FMUs' ``Ts``.
    coupling : {"exact", "jacobi"}
        ``"exact"``: the paper's loop (FMI 3.0: in Event Mode; FMI 2.0: relies
        on the FMUs answering reads after writes, warns with
        :class:`ExactCouplingWarning` when they are not swreg's).
        ``"jacobi"``: the conforming order of libcosim (see the module docstring).
    progress : bool
        Show a progress bar on a terminal for long runs.
    fmi_call_logger : callable, optional
        FMI 2.0 with ``coupling="exact"``: called with a line for every FMI
        call (fmpy's ``fmiCallLogger``); the loop then runs through fmpy's
        logging wrappers (slower, same results to the bit).
    **initial_states : array_like, optional
        ``x0``, ``xg0`` (plant) and ``xr0`` (regulator), set as the FMUs'
        parameters (the FMUs' defaults otherwise).

    Returns
    -------
    Results
        One row per sample ``t_k = t0 + k h``, ``k = 0 .. K-1``: the outputs
        the master read at ``t_k`` (for ``"jacobi"``: after the step to
        ``t_k``, before the inputs of sample ``k`` were set).

    Raises
    ------
    SimulationError, FMUError
        With the FMU's own log messages when a call fails.

    Notes
    -----
    The value references and buffers are prepared once; a sample costs eight
    FMI calls on FMI 2.0 and fourteen on FMI 3.0 in Event Mode (enter Event
    Mode, set sigma, exchange, update discrete states, enter Step Mode and
    step on each FMU), and no allocation.
    """
    if coupling not in COUPLINGS:
        raise SimulationError(f"unknown coupling {coupling!r}; expected one of {', '.join(COUPLINGS)}")
    states = _initial_states(initial_states)
    sigma = as_sigma(sigma)
    pd, rd = describe_fmu(plant_fmu), describe_fmu(regulator_fmu)
    entry = _coupling(pd, rd, coupling, fmi_call_logger)
    plant = entry.instance(plant_fmu, "plant", call_logger=fmi_call_logger, description=pd)
    reg = entry.instance(regulator_fmu, "regulator", call_logger=fmi_call_logger, description=rd)
    loop = None
    try:
        with plant, reg:
            plant.open(event_mode=entry.event_mode)
            reg.open(event_mode=entry.event_mode)
            sizes = _check_role(plant, PLANT_ROLE)
            p, m = sizes["e"], sizes["u"]
            rsizes = _check_role(reg, REGULATOR_ROLE)
            if rsizes["e"] != p or rsizes["u"] != m:
                raise SimulationError(f"interface mismatch: the plant has {p} errors and {m} inputs, the regulator "
                                      f"takes {rsizes['e']} errors and gives {rsizes['u']} inputs")
            for inst, who in ((plant, "plant"), (reg, "regulator")):
                inst.enter_initialization(t0, {k: v for name, x in states[who].items()
                                               for k, v in _params(inst, name, x).items()})
            if entry.initial_exchange and sigma.shape[0]:
                initial_exchange(plant, reg, sigma[0])
            ts = [_sampling_time(inst) for inst in (plant, reg)]
            plant.exit_initialization()
            reg.exit_initialization()
            if ts[0] is not None and ts[1] is not None and abs(ts[0] - ts[1]) > 1e-12 * max(1.0, ts[0]):
                raise SimulationError(f"sampling times differ: plant Ts = {ts[0]!r} s, regulator Ts = {ts[1]!r} s")
            h = float(step if step is not None else (ts[0] if ts[0] is not None else pd.step_size))
            K = sigma.shape[0]
            out = np.empty((K, 3 * p))
            u_out = np.empty((K, m))
            loop, run = entry.bind(plant, reg, p, m)
            run(sigma, float(t0), h, out, u_out, Progress(K, progress))
            return Results(time=t0 + h * np.arange(K), sigma=sigma.copy(), e=out[:, :p], y=out[:, p:2 * p],
                           r=out[:, 2 * p:], u=u_out)
    except _CallFailed as exc:
        raise SimulationError(f"co-simulation failed at sample {loop.k}: {exc}" + _logs(plant, reg)) from None
    except (SimulationError, FMUError):
        raise
    except Exception as exc:  # noqa: BLE001 - fmpy signals failures with plain exceptions
        k = getattr(loop, "k", -1)
        where = f" at sample {k}" if k >= 0 else ""
        raise SimulationError(f"co-simulation failed{where}: {exc}" + _logs(plant, reg)) \
            from (exc if debug_enabled() else None)


def _logs(*instances):
    logs = "; ".join(f"{inst.name}: {inst.messages()}" for inst in instances if inst.messages())
    return f" ({logs})" if logs else ""


def switching_table(switching_fmu):
    """The per-sample modes of a switching FMU (swreg's interface: Integer output ``sigma``, ``samples``).

    The FMU is run for ``samples`` samples and ``sigma`` read at each, so this
    works for either backend (and for any FMU with that interface).

    Raises
    ------
    FMUError, SimulationError
    """
    description = describe_fmu(switching_fmu)
    try:
        with instance_class(description)(switching_fmu, "switching", description=description) as inst:
            inst.open()
            _check_role(inst, SWITCHING_ROLE)
            if "samples" not in inst.vr:
                raise FMUError(f"{inst.path.name} is not a switching FMU of swreg (no 'samples')")
            inst.initialize()
            samples = int(inst.get_int(["samples"])[0])
            ts = float(_sampling_time(inst))
            table = np.empty(samples, dtype=int)
            for k in range(samples):
                table[k] = inst.get_int(["sigma"])[0]
                inst.do_step(k * ts, ts)
            return table
    except (FMUError, SimulationError):
        raise
    except Exception as exc:  # noqa: BLE001 - fmpy signals failures with plain exceptions
        raise FMUError(f"cannot read the switching table of {switching_fmu}: {exc}") from None
