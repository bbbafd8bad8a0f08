"""Hermite shape functions of one beam element, solved from the static bending equation and nodal conditions."""

import sympy as sp

x, l = sp.symbols("x l", positive=True)


def hermite_shape_functions():
    """Solve psi'''' = 0 on [0, l] for the four nodal conditions of eq. (6).

    Returns
    -------
    list of sympy.Expr, length 4
        psi_1..psi_4 in the element coordinate ``x`` and element length ``l``: unit displacement at the
        left node, unit rotation at the left node, unit displacement and unit rotation at the right node.
    """
    c = sp.symbols("c1:5")
    general = c[0] * x**3 + c[1] * x**2 + c[2] * x + c[3]  # general solution of psi'''' = 0
    assert sp.diff(general, x, 4) == 0
    slope = sp.diff(general, x)
    conditions = [general.subs(x, 0), slope.subs(x, 0), general.subs(x, l), slope.subs(x, l)]
    psis = []
    for j in range(4):
        targets = [1 if k == j else 0 for k in range(4)]
        sol = sp.solve([cond - t for cond, t in zip(conditions, targets)], c, dict=True)[0]
        psis.append(sp.expand(general.subs(sol)))
    return psis
