"""The perfuse step: the three-compartment Darcy problem (paper, eqs. reduced_multi_compartment1a-c).

fields.py   per-cell coefficients read from the homogenize step, checked against the mesh
forms.py    the coupled bilinear and linear forms (current or reference configuration)
solver.py   direct (MUMPS) and preconditioned Krylov solves with clear failures
postprocess.py  cell means of pressures, q_i, Darcy velocities and the mass balance
problem.py  one call: coefficients + mesh -> pressures and per-cell results
"""
