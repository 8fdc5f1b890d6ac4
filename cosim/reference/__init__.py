"""The numpy reference models of the loop (no FMUs): the oracle every engine is checked against.

- :mod:`cosim.reference.loop`: the paper's loop, one run (:func:`simulate_closed_loop`);
- :mod:`cosim.reference.couplings`: the loops other couplings produce (Jacobi, Step Mode);
- :mod:`cosim.reference.batch`: many runs at once, for campaigns.

Nothing here imports an FMU engine.
"""
