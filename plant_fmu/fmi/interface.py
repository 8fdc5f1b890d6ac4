"""An FMU's interface written once, as data.

Every FMU that swreg exports (plant, regulator, switching signal) declares its
variables here: names, causality, variability, initial, start, description,
value references, output dependencies and InitialUnknowns.  The same
:class:`Interface` drives every backend (the native C generator and the
pythonfmu slaves), the modelDescription writer, the master, the SSP writer and
the C host.  Indexed variables form *groups*: the group ``e`` of size 2 is
``e[1]``, ``e[2]``, with consecutive value references.

Value references are unique over all variables of an FMU (whatever their
type), in declaration order from 0, as FMI 3.0 requires and FMI 2.0 allows.

Consumers that only have an FMU file rebuild the groups from its
modelDescription with :func:`groups_of`, so no module writes ``f"e[{j}]"``
lists of its own.
"""

from dataclasses import dataclass, field

from ..errors import FMUError

__all__ = ["Variable", "Interface", "InterfaceBuilder", "indexed", "groups_of", "PLANT_ROLE", "REGULATOR_ROLE",
           "SWITCHING_ROLE", "Role", "STEPS_BETWEEN_SAMPLES"]

#: The fixed parameter, last in every swreg FMU, that lets a step end between two sample instants (0: no, the
#: default; 1: yes).  ``system.ssp`` sets it to 1, so that importers which ignore its step size (OMSimulator's
#: Python API runs at 1 ms) still reproduce the sampled loop.
STEPS_BETWEEN_SAMPLES = "steps_between_samples"


def indexed(prefix, count):
    """``[prefix[1], ..., prefix[count]]``: the names of an indexed group."""
    return [f"{prefix}[{j}]" for j in range(1, count + 1)]


@dataclass(frozen=True)
class Variable:
    """One FMU variable.

    Attributes
    ----------
    name : str
    vr : int
        Value reference (unique in the FMU).
    type : str
        ``"Real"`` or ``"Integer"`` (FMI 3.0: ``Float64`` / ``Int32``).
    causality : str
        ``"parameter"``, ``"calculatedParameter"``, ``"input"`` or ``"output"``.
    variability : str
        ``"fixed"``, ``"discrete"`` or ``"continuous"``.
    initial : str or None
        ``"exact"``, ``"calculated"`` or None (the standard's default).
    start : float or int or None
    description : str
    group : str
        The indexed group (``"e"`` for ``e[2]``) or the name itself.
    min, max : float or int or None
        The declared range (for ``sigma``: ``0..N``, 0 standing for "unset").
    """

    name: str
    vr: int
    type: str
    causality: str
    variability: str
    initial: str = None
    start: object = None
    description: str = ""
    group: str = ""
    min: object = None
    max: object = None


@dataclass(frozen=True, eq=False)
class Interface:
    """The interface of one FMU.

    Attributes
    ----------
    kind : str
        ``"plant"``, ``"regulator"`` or ``"switching"``.
    model_name : str
    description : str
    variables : tuple of Variable
    outputs : dict
        Output name -> names it depends on directly (``ModelStructure/Outputs``).
    initial_unknowns : dict
        Name -> names it depends on at initialization (``ModelStructure/InitialUnknowns``).
    default_experiment : tuple
        ``(start, stop, step)`` in seconds.
    """

    kind: str
    model_name: str
    description: str
    variables: tuple
    outputs: dict
    initial_unknowns: dict
    default_experiment: tuple
    _by_name: dict = field(default=None, repr=False)

    def __post_init__(self):
        object.__setattr__(self, "_by_name", {v.name: v for v in self.variables})
        for table in (self.outputs, self.initial_unknowns):
            for name, deps in table.items():
                for d in (name, *deps):
                    if d not in self._by_name:
                        raise FMUError(f"interface {self.kind}: dependency on unknown variable {d}")

    def __getitem__(self, name):
        return self._by_name[name]

    def __contains__(self, name):
        return name in self._by_name

    def group(self, name):
        """The variables of group ``name`` in index order (a scalar is a group of one)."""
        return [v for v in self.variables if v.group == name]

    def count(self, group):
        return len(self.group(group))

    def first_vr(self, group):
        g = self.group(group)
        return g[0].vr if g else -1

    @property
    def groups(self):
        """Group names in declaration order."""
        seen = []
        for v in self.variables:
            if v.group not in seen:
                seen.append(v.group)
        return seen

    def to_dict(self):
        """A JSON-able form (the pythonfmu slaves register their variables from it)."""
        return {"kind": self.kind, "model_name": self.model_name, "description": self.description,
                "variables": [{"name": v.name, "vr": v.vr, "type": v.type, "causality": v.causality,
                               "variability": v.variability, "initial": v.initial, "start": v.start,
                               "description": v.description, "group": v.group, "min": v.min, "max": v.max}
                              for v in self.variables],
                "outputs": {k: list(d) for k, d in self.outputs.items()},
                "initial_unknowns": {k: list(d) for k, d in self.initial_unknowns.items()},
                "default_experiment": list(self.default_experiment)}


class InterfaceBuilder:
    """Declare variables in order; :meth:`build` freezes them into an :class:`Interface`."""

    def __init__(self, kind, model_name, description):
        self.kind, self.model_name, self.description = kind, model_name, description
        self._vars = []
        self.outputs = {}
        self.initial_unknowns = {}

    def add(self, group, count=None, *, type="Real", causality, variability, initial=None, start=None,
            description="", limits=(None, None)):
        """Add a scalar (``count=None``) or an indexed group ``group[1..count]``.

        ``description`` may contain ``{j}`` (the 1-based index); ``start`` may be a
        sequence (one value per element) or one value for all; ``limits`` is the
        ``(min, max)`` of every element (``None``: no bound).
        """
        min, max = limits
        names = [group] if count is None else indexed(group, count)
        for j, name in enumerate(names):
            s = start[j] if isinstance(start, (list, tuple)) else start
            if s is not None:
                s = int(s) if type == "Integer" else float(s)
            self._vars.append(Variable(name=name, vr=len(self._vars), type=type, causality=causality,
                                       variability=variability, initial=initial, start=s,
                                       description=description.format(j=j + 1), group=group, min=min,
                                       max=max))
        return names

    def add_mode_input(self, n_modes):
        """The switching signal's input ``sigma`` and the parameter ``sigma_when_unset`` of a switched model."""
        self.add("sigma", type="Integer", causality="input", variability="discrete", start=1, limits=(0, n_modes),
                 description=f"active mode 1..{n_modes} (switching signal; 0: unset, see sigma_when_unset)")
        self.add("sigma_when_unset", type="Integer", causality="parameter", variability="fixed", initial="exact",
                 start=0, description="mode to use while sigma is 0, for engines that start their connections at "
                                      "zero (e.g. fmpy's SSP engine); 0 (default): a sigma of 0 is an error")

    def build(self, default_experiment):
        """Freeze the declared variables, then the step policy every swreg FMU has, into an :class:`Interface`.

        Every FMU ends with the fixed parameter ``steps_between_samples``
        (Integer, 0 or 1; see :data:`STEPS_BETWEEN_SAMPLES`): 0 (default), a step
        must end on the sample grid ``t0 + k Ts``, else it is refused with an
        error; 1, a step may end between two samples.  The native core and the
        pythonfmu slaves read it by this name.
        """
        if all(v.name != STEPS_BETWEEN_SAMPLES for v in self._vars):
            self._add_step_policy()
        return Interface(kind=self.kind, model_name=self.model_name, description=self.description,
                         variables=tuple(self._vars), outputs=dict(self.outputs),
                         initial_unknowns=dict(self.initial_unknowns),
                         default_experiment=tuple(float(t) for t in default_experiment))

    def _add_step_policy(self):
        self.add(STEPS_BETWEEN_SAMPLES, type="Integer", causality="parameter", variability="fixed",
                 initial="exact", start=0, limits=(0, 1),
                 description="1: a step may end between sample instants (the FMU advances at every sample instant "
                             "the step reaches, with the inputs it had at the step's start, and holds its outputs in "
                             "between); 0 (default): a step must end on the sample grid t0 + k*Ts, else it is "
                             "refused with an error")


def groups_of(names):
    """Group the variable names of an FMU: ``{"e": ["e[1]", "e[2]"], "sigma": ["sigma"], ...}``.

    Indexed names are kept in index order, counting from 1 without gaps (a
    group with a gap stops at it).
    """
    names = list(names)
    present = set(names)
    out = {}
    for name in names:
        base = name.split("[", 1)[0] if name.endswith("]") and "[" in name else name
        if base in out:
            continue
        if base == name:
            out[base] = [name]
            continue
        group, j = [], 1
        while f"{base}[{j}]" in present:
            group.append(f"{base}[{j}]")
            j += 1
        out[base] = group
    return out


@dataclass(frozen=True)
class Role:
    """What the master and the hosts expect of an FMU: groups by causality."""

    name: str
    inputs: tuple
    outputs: tuple
    parameters: tuple


PLANT_ROLE = Role("plant", inputs=("u", "sigma"), outputs=("e", "y", "r"), parameters=("x0", "xg0"))
REGULATOR_ROLE = Role("regulator", inputs=("e", "sigma"), outputs=("u",), parameters=("xr0",))
SWITCHING_ROLE = Role("switching", inputs=(), outputs=("sigma",), parameters=())
