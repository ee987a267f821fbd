"""The grow step: hyperperfusion-driven poroelastic finite growth (paper, section growth model).

law.py        the evolution law theta_dot = k(theta) gamma(q_supply) as pure functions
calibrate.py  least-squares fit of k+ and m+ to (time, relative mass) data with gamma = 1
mechanics.py  total-Lagrangian hyperelastic problem with F = Fe Fg, p_micro and boundary springs
loop.py       the staggered time loop: perfusion (reference configuration) -> mechanics -> theta
"""
