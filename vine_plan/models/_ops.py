"""Backend switch so each model equation is written once and evaluated three ways.

Model functions are written on scalar components (x, y, z as separate values) with
``+ - * /`` and the functions of the namespace returned by :func:`ops`. The same code
then runs on Python floats (``math``: fastest for one point), on NumPy arrays of any
shape (vectorized batches, broadcasting) and on CasADi ``SX``/``MX`` expressions (for
the planner's NLPs and for exact derivatives). CasADi is imported only when a symbolic
value is seen, so the core imports fast.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np


def _is_casadi(x) -> bool:
    return type(x).__module__.startswith("casadi")


def _math_where(cond, a, b):
    return a if cond else b


_MATH = SimpleNamespace(
    name="math",
    sqrt=math.sqrt,
    sin=math.sin,
    cos=math.cos,
    tan=math.tan,
    atan2=math.atan2,
    acos=math.acos,
    exp=math.exp,
    log=math.log,
    fmax=max,
    fmin=min,
    fabs=abs,
    where=_math_where,
    pi=math.pi,
    tanh=math.tanh,
)
_NUMPY = SimpleNamespace(
    name="numpy",
    sqrt=np.sqrt,
    sin=np.sin,
    cos=np.cos,
    tan=np.tan,
    atan2=np.arctan2,
    acos=np.arccos,
    exp=np.exp,
    log=np.log,
    fmax=np.maximum,
    fmin=np.minimum,
    fabs=np.abs,
    where=np.where,
    pi=math.pi,
    tanh=np.tanh,
)
_CASADI: list[SimpleNamespace] = []


def _casadi_ops() -> SimpleNamespace:
    if not _CASADI:
        import casadi as ca

        _CASADI.append(
            SimpleNamespace(
                name="casadi",
                sqrt=ca.sqrt,
                sin=ca.sin,
                cos=ca.cos,
                tan=ca.tan,
                atan2=ca.atan2,
                acos=ca.acos,
                exp=ca.exp,
                log=ca.log,
                fmax=ca.fmax,
                fmin=ca.fmin,
                fabs=ca.fabs,
                where=ca.if_else,
                pi=math.pi,
                tanh=ca.tanh,
            )
        )
    return _CASADI[0]


def ops(*values) -> SimpleNamespace:
    """The namespace of functions that fits ``values``: casadi, numpy or math."""
    array = False
    for v in values:
        if _is_casadi(v):
            return _casadi_ops()
        array = array or isinstance(v, np.ndarray)
    return _NUMPY if array else _MATH
