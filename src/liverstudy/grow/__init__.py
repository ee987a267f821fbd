"""The grow step: hyperperfusion-driven poroelastic finite growth (paper, section growth model).

law.py            the evolution law theta_dot = k(theta) gamma(q_supply) as pure functions
calibrate.py      least-squares fit of k+ and m+ to (time, relative mass) data with gamma = 1
mechanics.py      total-Lagrangian hyperelastic problem with F = Fe Fg, p_micro and boundary springs
loop.py           the staggered time loop: perfusion (reference configuration) -> mechanics -> theta
history.py        the per-step and per-output-time record of a run, as the growth dataset
step.py           the front door: files in, growth.nc and its pictures out
calibrate_step.py the calibrate command's front door
"""
