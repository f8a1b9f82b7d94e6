"""Formulas in x from text, for the command line's ``--xi``/``--b`` and the scene
files' ``target``/``slip``: a whitelist of Python's syntax tree, evaluated with
numpy. Nothing is ever ``eval``'d.

Allowed: numbers, the variable ``x``, the constants ``pi`` and ``e``, ``+ - * /
**`` (and unary ``+ -``), parentheses, and one-argument calls of the functions
in :data:`FUNCTIONS`.
"""
from __future__ import annotations

import ast
import math

import numpy as np

__all__ = ["Formula", "FUNCTIONS"]

_FUNCS = {name: getattr(np, name) for name in
          ("sin", "cos", "tan", "sinh", "cosh", "tanh", "exp", "log", "sqrt", "arctanh", "arctan", "abs")}
_CONSTS = {"pi": math.pi, "e": math.e}
_BINOPS = {ast.Add: np.add, ast.Sub: np.subtract, ast.Mult: np.multiply, ast.Div: np.divide, ast.Pow: np.power}
_UNOPS = {ast.UAdd: np.positive, ast.USub: np.negative}
_MAX_FORMULA = 500


class Formula:
    """A function of x parsed from text by a whitelist of Python's syntax tree.

    Allowed: numbers, the variable ``x``, the constants ``pi`` and ``e``,
    ``+ - * / **`` (and unary ``+ -``), parentheses, and one-argument calls of
    the functions in :data:`FUNCTIONS`. Numbers are taken as floats, so ``10**10**10``
    overflows to inf instead of building a huge integer. Anything else raises
    ValueError naming the offending piece.
    """

    def __init__(self, text: str):
        if not isinstance(text, str) or not text.strip():
            raise ValueError("formula must be a non-empty string")
        if len(text) > _MAX_FORMULA:
            raise ValueError(f"formula longer than {_MAX_FORMULA} characters")
        self.text = text.strip()
        try:
            tree = ast.parse(text.strip(), mode="eval")
        except (SyntaxError, RecursionError, MemoryError) as exc:
            raise ValueError(f"cannot parse formula {text!r}: {getattr(exc, 'msg', exc)}") from None
        self._body = tree.body
        self._check(self._body)

    def _check(self, node):
        if isinstance(node, ast.Constant):
            if isinstance(node.value, bool) or not isinstance(node.value, (int, float)):
                raise ValueError(f"only real numbers are allowed as constants; got {node.value!r}")
        elif isinstance(node, ast.Name):
            if node.id != "x" and node.id not in _CONSTS:
                raise ValueError(f"unknown name {node.id!r}; allowed: x, {', '.join(_CONSTS)}")
        elif isinstance(node, ast.BinOp):
            if type(node.op) not in _BINOPS:
                raise ValueError(f"operator {type(node.op).__name__} is not allowed; use + - * / **")
            self._check(node.left)
            self._check(node.right)
        elif isinstance(node, ast.UnaryOp):
            if type(node.op) not in _UNOPS:
                raise ValueError(f"operator {type(node.op).__name__} is not allowed")
            self._check(node.operand)
        elif isinstance(node, ast.Call):
            if not isinstance(node.func, ast.Name) or node.func.id not in _FUNCS:
                raise ValueError(f"only the functions {', '.join(_FUNCS)} may be called")
            if len(node.args) != 1 or node.keywords:
                raise ValueError(f"{node.func.id} takes exactly one argument")
            self._check(node.args[0])
        else:
            raise ValueError(f"{type(node).__name__} is not allowed in a formula")

    def _eval(self, node, x):
        if isinstance(node, ast.Constant):
            return np.float64(node.value)
        if isinstance(node, ast.Name):
            return x if node.id == "x" else np.float64(_CONSTS[node.id])
        if isinstance(node, ast.BinOp):
            return _BINOPS[type(node.op)](self._eval(node.left, x), self._eval(node.right, x))
        if isinstance(node, ast.UnaryOp):
            return _UNOPS[type(node.op)](self._eval(node.operand, x))
        return _FUNCS[node.func.id](self._eval(node.args[0], x))

    def __call__(self, x):
        x = np.asarray(x, dtype=float)
        with np.errstate(all="ignore"):  # the solver's input checks report non-finite values
            out = self._eval(self._body, x)
        return np.broadcast_to(np.asarray(out, dtype=float), x.shape).copy()

    def __repr__(self):
        return f"Formula({self.text!r})"


#: Names of the functions a formula may call.
FUNCTIONS = tuple(_FUNCS)
