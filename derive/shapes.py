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
    A, _ = sp.linear_eq_to_matrix(conditions, c)  # conditions are linear in the coefficients
    coeffs = A.inv()  # column j: the coefficients of psi_j (unit value of condition j, zero for the others)
    return [sp.expand(sum(coeffs[k, j] * term for k, term in enumerate((x**3, x**2, x, 1)))) for j in range(4)]
