"""The plant + exosystem FMU: its interface, its equations' data, and the export."""

from pathlib import Path

from plant_fmu.validate import as_vector
from plant_fmu.fmi import DEFAULT_BACKEND, DEFAULT_FMI_VERSION, FMUModel, InterfaceBuilder, export_fmu

__all__ = ["build_plant_fmu", "plant_fmu_data", "plant_interface", "plant_model"]

C_SOURCE = Path(__file__).resolve().with_name("plant.c")
SLAVE = Path(__file__).resolve().with_name("slave.py")


def _stop_time(spec):
    ex = spec.experiment
    return (ex.samples if ex is not None and ex.samples else 100) * spec.sampling_time


def plant_interface(spec, x0, xg0, stop_time):
    """The plant FMU's variables, dependencies and default experiment (one declaration for every backend).

    Inputs ``u[1..m]`` (Real), ``sigma`` (Integer, discrete); parameter
    ``sigma_when_unset``; outputs ``e``, ``y``, ``r`` (``[1..p]``); parameters
    ``x0[1..n]``, ``xg0[1..ng]``; calculated parameter ``Ts``.  Every output
    depends on ``sigma`` directly (the output at ``t_k`` uses ``sigma(k)``) and
    on no ``u`` (no feedthrough).
    """
    n, m, p, ng, N = spec.n, spec.m, spec.p, spec.ng, spec.n_modes
    b = InterfaceBuilder("plant", spec.name, "Discrete-time linear switching plant with exosystem (swreg)")
    b.add("u", m, causality="input", variability="continuous", start=0.0,
          description="plant input {j}, held over each step")
    b.add_mode_input(N)
    e = b.add("e", p, causality="output", variability="discrete", initial="calculated",
              description="error (reference minus output), component {j}, at the current sample")
    y = b.add("y", p, causality="output", variability="discrete", initial="calculated",
              description="regulated output C x, component {j}, at the current sample")
    r = b.add("r", p, causality="output", variability="discrete", initial="calculated",
              description="reference Eg xg, component {j}, at the current sample")
    xs = b.add("x0", n, causality="parameter", variability="fixed", initial="exact", start=list(x0),
               description="initial plant state {j}")
    xgs = b.add("xg0", ng, causality="parameter", variability="fixed", initial="exact", start=list(xg0),
                description="initial exosystem state {j}")
    b.add("Ts", causality="calculatedParameter", variability="fixed", initial="calculated",
          description="sampling time in seconds (fixed by the design)")
    for name in e + y + r:
        b.outputs[name] = ["sigma"]
    for names, deps in ((e, xs + xgs), (y, xs), (r, xgs)):
        for name in names:
            b.initial_unknowns[name] = ["sigma", "sigma_when_unset"] + deps
    b.initial_unknowns["Ts"] = []
    return b.build((0.0, stop_time, spec.sampling_time))


def plant_fmu_data(spec, x0=None, xg0=None, stop_time=None):
    """The data of the plant FMU (matrices, default initial states, stop time), as JSON-able dict."""
    x0, xg0, _ = spec.initial_state(x0, xg0)
    stop_time = _stop_time(spec) if stop_time is None else float(stop_time)
    modes = [{k: getattr(mo, k).tolist() for k in ("A", "B", "C", "Ag", "Eg", "D")} for mo in spec.modes]
    return {"format": "swreg-plant-fmu", "version": 1, "name": spec.name, "Ts": spec.sampling_time,
            "modes": modes, "x0": x0.tolist(), "xg0": xg0.tolist(), "stop_time": stop_time}


def plant_model(spec, x0=None, xg0=None, stop_time=None):
    """The plant as an :class:`~plant_fmu.fmi.FMUModel`, ready for any backend."""
    n, p, ng = spec.n, spec.p, spec.ng
    if x0 is not None:
        x0 = as_vector(x0, "x0", size=n)
    if xg0 is not None:
        xg0 = as_vector(xg0, "xg0", size=ng)
    data = plant_fmu_data(spec, x0, xg0, stop_time)
    itf = plant_interface(spec, data["x0"], data["xg0"], data["stop_time"])
    arrays = {f"swreg_{k}": [x for mo in spec.modes for x in getattr(mo, k).ravel()]
              for k in ("A", "B", "C", "Ag", "Eg", "D")}
    return FMUModel(interface=itf, model_identifier="swreg_plant", c_source=C_SOURCE,
                    defines={"N_MODES": spec.n_modes, "NX": n, "NU": spec.m, "NP": p, "NG": ng}, arrays=arrays,
                    state_size=n + ng, slave_source=SLAVE, slave_data=data)


def build_plant_fmu(spec, dest, x0=None, xg0=None, overwrite=False, stop_time=None, backend=DEFAULT_BACKEND,
                    fmi_version=DEFAULT_FMI_VERSION, platforms=None):
    """Export the switching plant with its exosystem as ``plant.fmu``.

    Parameters
    ----------
    spec : SwitchingSystem
    dest : path
        File to write (``.fmu``); an existing file is kept unless ``overwrite``.
    x0, xg0 : array_like, optional
        Default values of the parameters ``x0[..]`` and ``xg0[..]`` (the spec's
        experiment or documented defaults otherwise).
    stop_time : float, optional
        Stop time of the DefaultExperiment (the spec's experiment length, else 100 samples).
    backend : {"native", "pythonfmu"}
        Generated C (default; needs a C compiler at export, nothing at run time)
        or pythonfmu (needs Python and numpy in the host at run time).
    fmi_version : {2, 3}
        FMI 2.0 (default) or FMI 3.0 Co-Simulation with Event Mode (native backend only).
    platforms : None, str or sequence of str
        Native backend: the binaries' platforms, ``"all"`` (default), ``"host"`` or FMI 3.0
        platform tuples (see :func:`plant_fmu.fmi.export_fmu`).

    Returns
    -------
    pathlib.Path

    Notes
    -----
    The variables are declared once in :func:`plant_interface`.
    """
    return export_fmu(plant_model(spec, x0, xg0, stop_time), dest, backend=backend, overwrite=overwrite,
                      fmi_version=fmi_version, platforms=platforms)
