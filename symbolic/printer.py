"""Print SymPy expressions as Python source that builds CasADi SX expressions.

Only text is produced here (this layer never imports casadi).  Common subexpressions are
shared through :func:`sympy.cse`, so each generated function is a straight-line program.
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp
from sympy.printing.precedence import precedence
from sympy.printing.str import StrPrinter

_FUNCTIONS = {
    "sin": "ca.sin", "cos": "ca.cos", "tan": "ca.tan", "asin": "ca.asin", "acos": "ca.acos",
    "atan": "ca.atan", "atan2": "ca.atan2", "sinh": "ca.sinh", "cosh": "ca.cosh", "tanh": "ca.tanh",
    "exp": "ca.exp", "log": "ca.log", "Abs": "ca.fabs", "sign": "ca.sign", "floor": "ca.floor",
    "ceiling": "ca.ceil", "erf": "ca.erf",
}


class CasadiPrinter(StrPrinter):
    """StrPrinter whose output is valid Python over ``import casadi as ca`` SX values."""

    printmethod = "_casadi"

    def __init__(self, names: dict[sp.Symbol, str]):
        super().__init__({"full_prec": True})
        self.names = names

    def _print_Symbol(self, expr):
        try:
            return self.names[expr]
        except KeyError:
            raise ValueError(f"symbol {expr} has no generated name (out of scope)") from None

    def _print_Function(self, expr):
        name = type(expr).__name__
        if name not in _FUNCTIONS:
            raise ValueError(f"no CasADi equivalent for function {name}")
        return f"{_FUNCTIONS[name]}({', '.join(self._print(a) for a in expr.args)})"

    def _print_Max(self, expr):
        return self._nary("ca.fmax", expr.args)

    def _print_Min(self, expr):
        return self._nary("ca.fmin", expr.args)

    def _nary(self, fn, args):
        out = self._print(args[0])
        for a in args[1:]:
            out = f"{fn}({out}, {self._print(a)})"
        return out

    def _print_Pow(self, expr, rational=False):
        b, e = expr.as_base_exp()
        if e == sp.S.Half:
            return f"ca.sqrt({self._print(b)})"
        if e == -sp.S.Half:
            return f"(1/ca.sqrt({self._print(b)}))"
        if e == -1:
            return f"(1/{self.parenthesize(b, precedence(expr))})"
        base = self.parenthesize(b, precedence(expr))
        if e.is_Integer:
            return f"{base}**{int(e)}"
        return f"{base}**({self._print(sp.Float(e, 17) if e.is_Rational else e)})"

    def _print_Rational(self, expr):
        return repr(float(expr))

    def _print_Half(self, expr):
        return "0.5"

    def _print_Integer(self, expr):
        return str(int(expr))

    def _print_Float(self, expr):
        return repr(float(expr))

    def _print_Pi(self, expr):
        return "ca.pi"

    def _print_Exp1(self, expr):
        return "ca.exp(1)"

    def _print_Infinity(self, expr):
        return "ca.inf"

    def _print_NegativeInfinity(self, expr):
        return "(-ca.inf)"

    def _print_Piecewise(self, expr):
        out = None
        for value, cond in reversed(expr.args):
            v = self._print(value)
            if cond == sp.true:
                out = v
            else:
                if out is None:
                    out = "float('nan')"
                out = f"ca.if_else({self._print(cond)}, {v}, {out})"
        return out

    def _print_Relational(self, expr):
        ops = {"<": "<", "<=": "<=", ">": ">", ">=": ">=", "==": "==", "!=": "!="}
        return f"({self._print(expr.lhs)} {ops[expr.rel_op]} {self._print(expr.rhs)})"

    def _print_And(self, expr):
        return self._nary("ca.logic_and", expr.args)

    def _print_Or(self, expr):
        return self._nary("ca.logic_or", expr.args)

    def _print_Not(self, expr):
        return f"ca.logic_not({self._print(expr.args[0])})"

    def _print_BooleanTrue(self, expr):
        return "1"

    def _print_BooleanFalse(self, expr):
        return "0"


@dataclass(frozen=True)
class FunctionSpec:
    """One generated casadi.Function: named vector inputs and named vector outputs."""

    name: str
    inputs: tuple[tuple[str, tuple[sp.Symbol, ...]], ...]
    outputs: tuple[tuple[str, tuple[sp.Expr, ...]], ...]
    doc: str = ""


def _identifier(i: int) -> str:
    return f"v{i}"


def print_function(spec: FunctionSpec) -> str:
    """Python source of ``def _<name>(): ... return ca.Function(...)``."""
    names: dict[sp.Symbol, str] = {}
    lines = [f"def _{spec.name}():"]
    if spec.doc:
        lines.append(f"    {spec.doc!r}")
    k = 0
    for group, symbols in spec.inputs:
        lines.append(f"    {group} = ca.SX.sym({group!r}, {len(symbols)})")
        for j, s in enumerate(symbols):
            if s in names:
                raise ValueError(f"{spec.name}: symbol {s} appears twice in the inputs")
            names[s] = _identifier(k)
            lines.append(f"    {names[s]} = {group}[{j}]  # {s}")
            k += 1
    flat = [sp.sympify(e) for _, exprs in spec.outputs for e in exprs]
    temps, reduced = sp.cse(flat, symbols=sp.numbered_symbols("cse_"), order="canonical")
    printer = CasadiPrinter(names)
    for sym, value in temps:
        text = printer.doprint(value)
        names[sym] = f"w{k}"
        lines.append(f"    {names[sym]} = {text}")
        k += 1
    outs, pos = [], 0
    for oname, exprs in spec.outputs:
        items = [printer.doprint(e) for e in reduced[pos:pos + len(exprs)]]
        pos += len(exprs)
        if items:
            outs.append(f"ca.SX(ca.vertcat({', '.join(items)}))")
        else:
            outs.append("ca.SX(0, 1)")
    in_groups = ", ".join(g for g, _ in spec.inputs)
    in_names = ", ".join(repr(g) for g, _ in spec.inputs)
    out_names = ", ".join(repr(o) for o, _ in spec.outputs)
    lines.append(f"    return ca.Function({spec.name!r}, [{in_groups}], [{', '.join(outs)}],")
    lines.append(f"                       [{in_names}], [{out_names}])")
    return "\n".join(lines) + "\n"
