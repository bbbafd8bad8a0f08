"""C99 printing of CSE'd expression blocks: expanded integer powers, 17 significant digits, checked inputs."""

import sympy as sp
from sympy.printing.c import C99CodePrinter


class FlexarmCPrinter(C99CodePrinter):
    """C99 printer with integer powers written as products and floats at 17 significant digits."""

    def __init__(self, symbol_names=None):
        super().__init__({"strict": False})
        self._names = symbol_names or {}

    def _print_Symbol(self, expr):
        return self._names.get(expr.name, expr.name)

    def _print_Pow(self, expr):
        base, exp = expr.as_base_exp()
        if exp.is_Integer and 1 <= int(exp) <= 8:
            b = self.parenthesize(base, 1000)  # atoms print bare; anything else is parenthesized
            return "(" + "*".join([b] * int(exp)) + ")"
        if exp.is_Integer and -8 <= int(exp) <= -1:
            return "(1.0/" + self._print_Pow(sp.Pow(base, -exp, evaluate=False)) + ")"
        return super()._print_Pow(expr)

    def _print_Rational(self, expr):
        if expr.q == 1:
            return f"{int(expr.p)}.0"
        return format(float(expr), ".17g")

    def _print_Integer(self, expr):
        return f"{int(expr)}.0"

    def _print_Float(self, expr):
        return format(float(expr), ".17g")


def check_free_symbols(exprs, allowed, where):
    """Raise ValueError naming any free symbol of ``exprs`` that is not an input of ``where``."""
    allowed_names = {s.name for s in allowed}
    extra = set()
    for e in exprs:
        extra |= {s.name for s in e.free_symbols if s.name not in allowed_names}
    if extra:
        raise ValueError(f"{where}: free symbols {sorted(extra)} are not inputs "
                         f"(allowed: {sorted(allowed_names)})")


def cse_block(outputs, allowed, where, indent="    ", names=None):
    """One CSE pass over all outputs of a function, printed as C statements.

    Parameters
    ----------
    outputs : list of (str, sympy.Expr)
        Left-hand sides (C lvalues) and their expressions.
    allowed : iterable of sympy.Symbol
        The inputs the function reads; any other free symbol is an error.
    where : str
        Function name, for error messages.

    Returns
    -------
    (str, set of str)
        The C statements and the names of the input symbols actually used.
    """
    exprs = [sp.sympify(e) for _, e in outputs]
    check_free_symbols(exprs, allowed, where)
    tmp = sp.numbered_symbols("t")
    replacements, reduced = sp.cse(exprs, symbols=tmp, optimizations=None, order="canonical")
    printer = FlexarmCPrinter(names)
    lines = []
    used = set()
    for s, e in replacements:
        used |= {x.name for x in e.free_symbols}
        lines.append(f"{indent}const double {s.name} = {printer.doprint(e)};")
    for (lhs, _), e in zip(outputs, reduced):
        used |= {x.name for x in e.free_symbols}
        lines.append(f"{indent}{lhs} = {printer.doprint(e)};")
    return "\n".join(lines), used
