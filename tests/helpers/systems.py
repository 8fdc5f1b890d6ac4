"""Seeded generators of switching systems built to be solvable or unsolvable.

Solvable systems are small perturbations of one nominal mode: the nominal
plant is a contraction (so ``P = I`` is a common Lyapunov matrix for every
mode near it) and, with a random ``C``, detectable with margin; common
quadratic detectability survives small perturbations because the LMI is
strict.  The regulator equations are satisfied exactly by drawing ``Π`` and
``Γ_i`` first and completing ``D_i = Π Ag - A_i Π - B_i Γ_i``,
``Eg = C Π``.  Each unsolvable system breaks one condition on purpose.
"""

import numpy as np

from plant_fmu.spec import spec_from_dict


def ramp_exosystem(p):
    """p independent discrete double integrators; reference j is state 2j-1."""
    ng = 2 * p
    Ag = np.zeros((ng, ng))
    Eg = np.zeros((p, ng))
    for j in range(p):
        Ag[2 * j:2 * j + 2, 2 * j:2 * j + 2] = [[1.0, 1.0], [0.0, 1.0]]
        Eg[j, 2 * j] = 1.0
    return Ag, Eg


def oscillator_exosystem(p, rng):
    """p harmonic oscillators with random frequencies (eigenvalues on the unit circle)."""
    ng = 2 * p
    Ag = np.zeros((ng, ng))
    Eg = np.zeros((p, ng))
    for j in range(p):
        w = rng.uniform(0.1, 0.6)
        Ag[2 * j:2 * j + 2, 2 * j:2 * j + 2] = [[np.cos(w), np.sin(w)], [-np.sin(w), np.cos(w)]]
        Eg[j, 2 * j] = 1.0
    return Ag, Eg


def _contraction(n, rng, norm=0.9):
    A = rng.standard_normal((n, n))
    return norm * A / np.linalg.norm(A, 2)


def _modes(n, m, p, n_modes, rng, spread=0.02):
    A0, B0 = _contraction(n, rng, 0.85), rng.standard_normal((n, m))
    As, Bs = [], []
    for _ in range(n_modes):
        As.append(A0 + spread * _contraction(n, rng, 1.0))
        Bs.append(B0 + spread * rng.standard_normal((n, m)))
    return As, Bs, rng.standard_normal((p, n))


def _complete(As, Bs, C, Ag, Eg0, rng, samples=60, name="random"):
    """Draw Π (with C Π = Eg0) and Γ_i, complete D_i, and build the spec."""
    n, p, ng = C.shape[1], C.shape[0], Ag.shape[0]
    Pi = np.linalg.pinv(C) @ Eg0
    kerC = np.linalg.svd(C)[2][p:].T
    Pi = Pi + 0.5 * kerC @ rng.standard_normal((n - p, ng))
    modes = {}
    Gamma0 = rng.standard_normal((Bs[0].shape[1], ng))
    for i, (A, B) in enumerate(zip(As, Bs), start=1):
        Gamma = Gamma0 + 0.02 * rng.standard_normal(Gamma0.shape)
        D = Pi @ Ag - A @ Pi - B @ Gamma
        modes[str(i)] = {"A": A.tolist(), "B": B.tolist(), "C": C.tolist(), "Ag": Ag.tolist(),
                         "Eg": (C @ Pi).tolist(), "D": D.tolist()}
    sigma = rng.integers(1, len(As) + 1, size=samples).tolist()
    return spec_from_dict({"name": name, "sampling_time_s": 0.1, "modes": modes,
                           "experiment": {"samples": samples, "sigma": sigma}})


def random_solvable_spec(n, m, p, n_modes, exo="ramp", seed=0):
    """A spec solvable by construction (see the module docstring)."""
    rng = np.random.default_rng(seed)
    Ag, Eg0 = ramp_exosystem(p) if exo == "ramp" else oscillator_exosystem(p, rng)
    As, Bs, C = _modes(n, m, p, n_modes, rng)
    return _complete(As, Bs, C, Ag, Eg0, rng, name=f"random_{exo}_{n}_{m}_{p}_{n_modes}_{seed}")


def _plain_spec(modes, ts=0.1):
    return spec_from_dict({"sampling_time_s": ts, "modes": {str(i + 1): {k: np.asarray(v).tolist()
                                                                          for k, v in mo.items()}
                                                             for i, mo in enumerate(modes)}})


def fewer_inputs_than_outputs(seed=0):
    """m = 1 < p = 2, two independent ramps, D = 0: no common Π, V*_R + P is too small."""
    rng = np.random.default_rng(seed)
    Ag, Eg = ramp_exosystem(2)
    As, Bs, C = _modes(5, 1, 2, 2, rng)
    return _plain_spec([dict(A=A, B=B, C=C, Ag=Ag, Eg=Eg) for A, B in zip(As, Bs)])


def different_steady_states(seed=0):
    """m = p = 1, D = 0: each mode alone has its own Π, and they differ: no common Π."""
    rng = np.random.default_rng(seed)
    Ag, Eg = ramp_exosystem(1)
    As, Bs, C = _modes(3, 1, 1, 2, rng, spread=0.3)
    return _plain_spec([dict(A=A, B=B, C=C, Ag=Ag, Eg=Eg) for A, B in zip(As, Bs)])


def undetectable_exosystem(seed=0):
    """A solvable system plus an exosystem constant that neither reference nor plant sees."""
    rng = np.random.default_rng(seed)
    Ag1, Eg1 = ramp_exosystem(1)
    Ag = np.block([[Ag1, np.zeros((2, 1))], [np.zeros((1, 2)), np.ones((1, 1))]])
    Eg0 = np.hstack([Eg1, np.zeros((1, 1))])
    As, Bs, C = _modes(4, 2, 1, 2, rng)
    spec = _complete(As, Bs, C, Ag, Eg0, rng).to_dict()
    for md in spec["modes"].values():  # no path from the constant to anything
        md["D"] = (np.array(md["D"]) * np.array([1.0, 1.0, 0.0])).tolist()
        md["Eg"] = (np.array(md["Eg"]) * np.array([1.0, 1.0, 0.0])).tolist()
    return spec_from_dict(spec)


def unstabilizable_plant(seed=0):
    """Regulator equations solvable, but an unstable plant eigenvalue 1.5 that u cannot reach."""
    rng = np.random.default_rng(seed)
    Ag, Eg0 = ramp_exosystem(1)
    base = np.diag([1.5, 0.5, 0.3])
    As = [base, 0.95 * base + np.diag([0.05, 0.0, 0.0])]
    B = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    C = np.array([[1.0, 1.0, 1.0]])
    return _complete(As, [B, B], C, Ag, Eg0, rng)


def near_boundary_spec(lam, seed=0):
    """A solvable-looking system with one extra plant state of eigenvalue ``lam``, reached by no input
    and seen by no output: the best decay rate of both the state feedback and the observer is ``lam``
    (the extra state decouples), so ``lam`` close to one puts synthesis on the boundary of the
    tolerance policy."""
    rng = np.random.default_rng(seed)
    Ag, Eg0 = ramp_exosystem(1)
    As, Bs, C = _modes(4, 2, 1, 2, rng)
    As = [np.block([[A, np.zeros((4, 1))], [np.zeros((1, 4)), lam * np.ones((1, 1))]]) for A in As]
    Bs = [np.vstack([B, np.zeros((1, 2))]) for B in Bs]
    C = np.hstack([C, np.zeros((1, 1))])
    return _complete(As, Bs, C, Ag, Eg0, rng, name=f"boundary_{lam}")
