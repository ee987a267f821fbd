"""The perfuse step: the three-compartment Darcy problem (paper, eqs. reduced_multi_compartment1a-c).

forms.py        the coupled bilinear and linear forms (current or reference configuration)
solver.py       direct (MUMPS) and preconditioned Krylov solves with clear failures
bounds.py       the physical-plausibility check: pressures within the trees' range
postprocess.py  cell means of pressures, q_i, Darcy velocities and the mass balance
problem.py      one object: coefficients + mesh -> pressures and per-cell results
step.py         the front door: files in, perfusion.nc out
"""
