"""Helper-reward expressions: an allow-list compiler from untrusted text to a batched reward function.

A reward designer types a helper reward such as ``-0.1 * (abs(theta) < 0.05)`` in the browser or through the
API; it is evaluated millions of times inside training. The text is never run as Python: it is parsed with
``ast.parse(source, mode="eval")`` (syntax only), every node is checked against an allow-list, and the tree is
compiled into small closures that evaluate a whole batch of transitions at once, in float64 numpy.

The language
============

Values are one number per step (a *scalar*) or a fixed-length vector per step (``obs``, ``next_obs``, a
continuous ``action`` and elementwise expressions of them). Every number is a float; a discrete action is
its integer index as a float. A per-step number combines with a vector entry by entry (``obs - theta``); two
vectors must have the same length. An expression may span several lines (no brackets needed) and carry ``#``
comments; text outside comments is ASCII.

Variables
    * the environment's named scalars (``theta``, ``torso_z``, ...; see
      :class:`~core.envs.variables.EnvDescription`), and ``next_<name>`` for the same scalar of the next
      observation;
    * ``obs``, ``next_obs`` (vectors of ``obs_dim``) and ``action``. Index them with a constant integer:
      ``obs[2]``. Negative indices count from the end as in Python (``obs[-1]`` is the last entry); an index
      outside ``-n .. n-1`` for this environment is an error. Slices and computed indices are not allowed;
    * ``action`` on a discrete environment (CartPole-v1, Acrobot-v1, ...) is one number per step, the index
      of the action taken, so ``action == 1`` and ``(theta > 0) == (action > 0.5)`` are rewards as written.
      ``action[0]`` (and ``action[-1]``) is the same number, and ``sum``, ``mean``, ``max``, ``min`` of it
      give it back (``norm`` its absolute value), so expressions written when it was a vector of one keep
      their meaning. On a continuous environment ``action`` is a vector of ``action_dim``, even when that is
      1 (Pendulum-v1, ContinuousCartPole-v0): write ``action[0]`` for its number. The type follows the kind
      of action space, not its size, so an expression means the same on every continuous environment;
    * ``t``: the step index within the episode, from 0; ``done``: 1.0 on the step that ended the episode.

    The names above and the function names are reserved: an environment scalar that happens to share one
    is still reachable as ``obs[i]``.

Operators
    ``+ - * /`` and ``**`` with a constant exponent between -16 and 16 (constant arithmetic such as ``1/2`` is
    fine); unary ``-`` and ``+``; comparisons ``== != < <= > >=`` give 1.0 or 0.0, and chains such as
    ``0 < theta < 0.05`` are allowed with Python's meaning (``0 < theta and theta < 0.05``);
    ``and``/``or``/``not`` are elementwise and give 1.0 or 0.0 (unlike Python's ``and``, which returns an
    operand); ``a if condition else b`` is elementwise (both branches are evaluated, for every step).
    A value is true when it is non-zero; NaN counts as true, as in Python.

Functions
    ``abs sqrt exp log sin cos tan tanh sign`` (elementwise); ``clip(x, lo, hi)`` (``= min(max(x, lo), hi)``);
    ``where(condition, a, b)``; ``min(a, b)``/``max(a, b)`` elementwise; ``min(v)``/``max(v)``, ``sum(v)``,
    ``mean(v)``, ``norm(v)`` (Euclidean) reduce a vector over its entries to one number per step;
    ``rand()``, one uniform draw in [-1, 1) per step from the generator passed at call time (each ``rand()``
    in the text draws separately).

Domain errors never raise: ``sqrt``/``log`` of a negative number, ``0 ** -1`` or ``1/0`` give NaN or inf,
and every non-finite output is replaced by 0 and counted (:attr:`HelperOutput.num_nonfinite`), so it never
reaches the learner. Outputs are then clipped to ``[-OUTPUT_BOUND, OUTPUT_BOUND]`` and counted
(:attr:`HelperOutput.num_clipped`). The result of the whole expression must be one number per step: a
constant is broadcast to every step; a vector must be reduced (``mean(abs(action))``), and the refusal of
one that is not names the reductions and suggests one for the expression.

Errors
======

Every refusal is a :class:`~core.rewards.errors.HelperRewardError` with a message and the 0-based character
span of the offending text: syntax errors (at the parser's position), unknown names and functions (with a
"did you mean" suggestion), wrong numbers of arguments, refused constructs by name ("attribute access is not
allowed"), out-of-range indices, a non-constant or too large exponent, and the size limits of
:mod:`core.rewards.source`.
"""

from __future__ import annotations

import ast
import dataclasses
import difflib
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, NamedTuple

import numpy as np

from core.envs.variables import EnvDescription, envs_with_variable
from core.rewards.array_namespace import NUMPY, Array, ArrayNamespace, require_numpy
from core.rewards.errors import HelperRewardError
from core.rewards.source import SourceMap, check_tree_size, parse_source, prescan_source

OUTPUT_BOUND: float = 1000.0
"""Helper outputs are clipped to ``[-OUTPUT_BOUND, OUTPUT_BOUND]`` (after non-finite values became 0).

Two to three orders of magnitude above the per-step primary reward of every listed environment (CartPole 1;
Hopper, Walker2d and HalfCheetah from about -1 to 10), so it never touches a sensible helper, but it keeps a
runaway expression (``exp(x)``, ``1/x`` near 0) from swamping r_p and the critics with values near 1e308.
"""
MAX_EXPONENT = 16
"""Largest accepted ``|e|`` in ``x ** e``."""
MAX_INTEGER_LITERAL = 10**15
"""Largest accepted ``|n|`` for an integer literal: below 2**53, so every accepted integer is an exact float."""

_RESERVED_VARIABLES = ("obs", "action", "next_obs", "t", "done")
_INDEXABLE = ("obs", "action", "next_obs")
_MAX_SHOWN_NAME = 40  # longer user-typed names are shortened in messages


class HelperInputs(NamedTuple):
    """A batch of ``B`` transitions, numpy arrays.

    Observations are raw (not normalised). Any numeric dtype is accepted; every input is evaluated in float64.
    """

    obs: Array
    """``[B, obs_dim]`` observations the actions were taken in."""
    action: Array
    """``[B, action_dim]`` actions; a discrete action is ``[B, 1]`` holding the integer index (``[B]`` is
    accepted when ``action_dim == 1``), which expressions read as one number per step."""
    next_obs: Array
    """``[B, obs_dim]`` observations the actions led to (the final observation when the episode ended)."""
    t: Array
    """``[B]`` step index within the episode, from 0."""
    done: Array
    """``[B]`` 1.0 (or True) where the episode ended at this step."""


@dataclass(frozen=True)
class HelperOutput:
    """The helper reward of a batch, made safe for the learner."""

    values: Array
    """``(B,)`` float64, finite and within ``±OUTPUT_BOUND``."""
    num_nonfinite: int
    """Rows whose value was NaN or ±inf and was replaced by 0."""
    num_clipped: int
    """Rows whose finite value was beyond ``±OUTPUT_BOUND`` and was clipped to it."""


class _EvalContext:
    """What the closures of one call read: the backend, the loaded inputs, the generator."""

    __slots__ = ("batch_size", "ns", "rng", "slots")

    def __init__(
        self,
        ns: ArrayNamespace,
        slots: list[Array],
        rng: np.random.Generator | None,
        batch_size: int,
    ) -> None:
        self.ns = ns
        self.slots = slots
        self.rng = rng
        self.batch_size = batch_size


Evaluate = Callable[[_EvalContext], Any]
"""A compiled sub-expression: a float (rare), or an array of shape ``(B,)`` or ``(B, width)``."""
Loader = Callable[[HelperInputs, ArrayNamespace], Array]
"""Reads one variable out of a batch, in the compute dtype."""


@dataclass(frozen=True, slots=True)
class _Compiled:
    """A compiled sub-expression and its static type."""

    evaluate: Evaluate | None
    """The closure; None for a compile-time constant."""
    constant: float | None
    """The value of a compile-time constant (folded from constant arithmetic); None otherwise."""
    width: int | None
    """None: one number per step; n: a vector of n numbers per step."""
    from_discrete_action: bool = False
    """One number per step computed elementwise from a discrete env's bare ``action``, which was a vector of
    one before it became a number: a reduction gives it back, so ``sum(action ** 2)`` still compiles."""

    def folded(self) -> float:
        """The constant's value (only for a compile-time constant, whose ``evaluate`` is None)."""
        if self.constant is None:
            raise AssertionError("folded() of a sub-expression that is not a constant")
        return self.constant


@dataclass(frozen=True)
class HelperFunction:
    """One function of the language, as the UI lists it."""

    name: str
    signature: str
    description: str
    arities: tuple[int, ...]


HELPER_FUNCTIONS: Mapping[str, HelperFunction] = MappingProxyType(
    {
        function.name: function
        for function in (
            HelperFunction("abs", "abs(x)", "absolute value, elementwise", (1,)),
            HelperFunction("sqrt", "sqrt(x)", "square root, elementwise (NaN below 0)", (1,)),
            HelperFunction("exp", "exp(x)", "e to the x, elementwise", (1,)),
            HelperFunction("log", "log(x)", "natural logarithm, elementwise (NaN below 0)", (1,)),
            HelperFunction("sin", "sin(x)", "sine (radians), elementwise", (1,)),
            HelperFunction("cos", "cos(x)", "cosine (radians), elementwise", (1,)),
            HelperFunction("tan", "tan(x)", "tangent (radians), elementwise", (1,)),
            HelperFunction("tanh", "tanh(x)", "hyperbolic tangent, elementwise", (1,)),
            HelperFunction("sign", "sign(x)", "-1, 0 or 1, elementwise", (1,)),
            HelperFunction("clip", "clip(x, lo, hi)", "x limited to [lo, hi], elementwise", (3,)),
            HelperFunction(
                "where", "where(condition, a, b)", "a where condition is non-zero, else b", (3,)
            ),
            HelperFunction(
                "min",
                "min(a, b) or min(v)",
                "elementwise minimum, or the smallest entry of v",
                (1, 2),
            ),
            HelperFunction(
                "max",
                "max(a, b) or max(v)",
                "elementwise maximum, or the largest entry of v",
                (1, 2),
            ),
            HelperFunction("sum", "sum(v)", "sum of the entries of a vector", (1,)),
            HelperFunction("mean", "mean(v)", "mean of the entries of a vector", (1,)),
            HelperFunction("norm", "norm(v)", "Euclidean length of a vector", (1,)),
            HelperFunction("rand", "rand()", "uniform in [-1, 1), a fresh draw per step", (0,)),
        )
    }
)
"""The functions of the language by name (the allow-list of callables)."""

# Elementwise functions of one argument, by name: how to apply them on a backend.
_UNARY_FUNCTIONS: dict[str, Callable[[ArrayNamespace, Array], Array]] = {
    "abs": lambda ns, x: ns.abs(x),
    "sqrt": lambda ns, x: ns.sqrt(x),
    "exp": lambda ns, x: ns.exp(x),
    "log": lambda ns, x: ns.log(x),
    "sin": lambda ns, x: ns.sin(x),
    "cos": lambda ns, x: ns.cos(x),
    "tan": lambda ns, x: ns.tan(x),
    "tanh": lambda ns, x: ns.tanh(x),
    "sign": lambda ns, x: ns.sign(x),
}
_REDUCTIONS = ("sum", "mean", "norm", "max", "min")
"""The functions that reduce a vector to one number per step, in the order the refusal names them."""

_BINARY_OPERATORS: dict[type[ast.operator], Callable[[ArrayNamespace, Any, Any], Any]] = {
    ast.Add: lambda _ns, a, b: a + b,
    ast.Sub: lambda _ns, a, b: a - b,
    ast.Mult: lambda _ns, a, b: a * b,
    ast.Div: lambda _ns, a, b: a / b,
    ast.Pow: lambda _ns, a, b: a**b,
}
_REFUSED_OPERATORS: dict[type[ast.AST], str] = {
    ast.FloorDiv: "operator '//' is not allowed; use / (and a comparison if you need a step)",
    ast.Mod: "operator '%' is not allowed",
    ast.MatMult: "operator '@' is not allowed",
    ast.LShift: "operator '<<' is not allowed",
    ast.RShift: "operator '>>' is not allowed",
    ast.BitOr: "operator '|' is not allowed; use 'or'",
    ast.BitAnd: "operator '&' is not allowed; use 'and'",
    ast.BitXor: "operator '^' is not allowed; for powers use **",
    ast.Invert: "operator '~' is not allowed; use 'not'",
    ast.Is: "operator 'is' is not allowed; use ==",
    ast.IsNot: "operator 'is not' is not allowed; use !=",
    ast.In: "operator 'in' is not allowed",
    ast.NotIn: "operator 'not in' is not allowed",
}
_COMPARISONS: dict[type[ast.cmpop], Callable[[Any, Any], Any]] = {
    ast.Eq: lambda a, b: a == b,
    ast.NotEq: lambda a, b: a != b,
    ast.Lt: lambda a, b: a < b,
    ast.LtE: lambda a, b: a <= b,
    ast.Gt: lambda a, b: a > b,
    ast.GtE: lambda a, b: a >= b,
}
# Constructs that are refused outright, with the message the designer sees.
_REFUSED_NODES: dict[type[ast.AST], str] = {
    ast.Attribute: "attribute access is not allowed",
    ast.Lambda: "lambda is not allowed",
    ast.ListComp: "comprehensions are not allowed",
    ast.SetComp: "comprehensions are not allowed",
    ast.DictComp: "comprehensions are not allowed",
    ast.GeneratorExp: "comprehensions are not allowed",
    ast.JoinedStr: "f-strings are not allowed",
    ast.FormattedValue: "f-strings are not allowed",
    ast.NamedExpr: "assignment (:=) is not allowed",
    ast.Starred: "starred arguments (*x) are not allowed",
    ast.List: "lists are not allowed; the expression gives one number per step",
    ast.Tuple: "tuples are not allowed; the expression gives one number per step",
    ast.Set: "sets are not allowed",
    ast.Dict: "dicts are not allowed",
    ast.Slice: "slices are not allowed; index with a constant integer such as obs[2]",
    ast.Await: "await is not allowed",
    ast.Yield: "yield is not allowed",
    ast.YieldFrom: "yield is not allowed",
}


def _shown(name: str) -> str:
    """A user-typed name, shortened for a message."""
    return name if len(name) <= _MAX_SHOWN_NAME else name[: _MAX_SHOWN_NAME - 3] + "..."


def _suggestion(name: str, candidates: Sequence[str]) -> str:
    """``"; did you mean 'theta'?"`` or ``""`` (case-insensitive exact match first, then difflib)."""
    if len(name) > 64:  # nobody mistypes 64 characters; keep difflib's quadratic work small
        return ""
    lowered = {candidate.lower(): candidate for candidate in candidates}
    if name.lower() in lowered:
        return f"; did you mean '{lowered[name.lower()]}'?"
    matches = difflib.get_close_matches(name, candidates, n=3, cutoff=0.6)
    if not matches:
        return ""
    if len(matches) == 1:
        return f"; did you mean '{matches[0]}'?"
    return (
        "; did you mean "
        + ", ".join(f"'{match}'" for match in matches[:-1])
        + f" or '{matches[-1]}'?"
    )


def _fold(op: Callable[..., Any], values: Sequence[float]) -> float:
    """Evaluate ``op`` on constants at compile time, with numpy's float64 rules (1/0 = inf, no exceptions)."""
    with NUMPY.error_state():
        try:
            return float(op(NUMPY, *(np.float64(value) for value in values)))
        except (ArithmeticError, ValueError):  # numpy raises none of these under errstate; be safe
            return math.nan


def _constant(value: float) -> _Compiled:
    return _Compiled(evaluate=None, constant=float(value), width=None)


class _Compiler:
    """Walks one syntax tree top-down, refusing anything outside the language, building closures."""

    def __init__(self, env: EnvDescription, source_map: SourceMap) -> None:
        self._env = env
        self._map = source_map
        self._loaders: list[Loader] = []
        self._slot_by_key: dict[tuple[str, int | None], int] = {}
        self.uses_random = False
        # The arrays' own lengths: what an index is checked against (a discrete action is 1 wide there).
        widths = {"obs": env.obs_dim, "next_obs": env.obs_dim, "action": env.action_dim}
        self._vector_widths = widths
        # name -> (input field, column or None for the whole field)
        variables: dict[str, tuple[str, int | None]] = {}
        for scalar in env.scalars:
            variables[scalar.name] = ("obs", scalar.index)
            variables[f"next_{scalar.name}"] = ("next_obs", scalar.index)
        # The language's own names win over an environment scalar that happens to share one.
        variables.update({name: (name, None) for name in _RESERVED_VARIABLES})
        self._discrete_action = env.action_width is None
        if self._discrete_action:
            variables["action"] = ("action", 0)  # the index, one number; shares action[0]'s slot
        for name in HELPER_FUNCTIONS:
            variables.pop(name, None)
        self._variables = variables

    # -- helpers ---------------------------------------------------------------------------------------------

    def _variables_hint(self) -> str:
        """``CartPole-v1's variables: x, x_dot, theta, theta_dot (each also next_<name>), obs, action, ...``."""
        names = [scalar.name for scalar in self._env.scalars]
        if len(names) > 24:  # a long generic list: its range says it all
            names = [names[0], names[1], "...", names[-1]]
        scalars = f"{', '.join(names)} (each also next_<name>), " if names else ""
        return f"{self._env.env_id}'s variables: {scalars}{', '.join(_RESERVED_VARIABLES)}"

    def _error(self, message: str, node: ast.AST) -> HelperRewardError:
        return self._map.error(message, node)

    def _load(self, field: str, column: int | None) -> _Compiled:
        """A variable read from the batch: loaded once per call into a slot, however often it is used."""
        key = (field, column)
        slot = self._slot_by_key.get(key)
        if slot is None:
            slot = len(self._loaders)
            self._slot_by_key[key] = slot
            self._loaders.append(_loader(field, column))

        def load(ctx: _EvalContext) -> Array:
            return ctx.slots[slot]

        width = self._vector_widths[field] if column is None and field in _INDEXABLE else None
        return _Compiled(evaluate=load, constant=None, width=width)

    @staticmethod
    def _runtime(child: _Compiled, width: int | None) -> Evaluate:
        """The child as a closure, shaped to combine with a vector of ``width`` when it is one per step."""
        if child.evaluate is None:
            constant = child.folded()

            def constant_value(_ctx: _EvalContext) -> float:
                return constant

            return constant_value
        evaluate = child.evaluate
        if width is not None and child.width is None:

            def as_column(ctx: _EvalContext) -> Array:
                return evaluate(ctx)[..., None]  # [B] -> [B, 1] broadcasts against [B, width]

            return as_column
        return evaluate

    def _common_width(self, children: Sequence[_Compiled], node: ast.AST) -> int | None:
        widths = [child.width for child in children if child.width is not None]
        if len(set(widths)) > 1:
            lengths = " and ".join(str(width) for width in dict.fromkeys(widths))
            raise self._error(f"cannot combine vectors of different lengths ({lengths})", node)
        return widths[0] if widths else None

    def _elementwise(
        self, op: Callable[..., Any], children: Sequence[_Compiled], node: ast.AST
    ) -> _Compiled:
        """``op(ns, *children)`` elementwise: folded when every child is constant, else a closure."""
        width = self._common_width(children, node)
        if all(child.evaluate is None for child in children):
            return _constant(_fold(op, [child.folded() for child in children]))
        functions = [self._runtime(child, width) for child in children]
        if len(functions) == 1:
            (first,) = functions

            def evaluate(ctx: _EvalContext) -> Array:
                return op(ctx.ns, first(ctx))

        elif len(functions) == 2:
            first, second = functions

            def evaluate(ctx: _EvalContext) -> Array:
                return op(ctx.ns, first(ctx), second(ctx))

        else:

            def evaluate(ctx: _EvalContext) -> Array:
                return op(ctx.ns, *(function(ctx) for function in functions))

        from_action = width is None and any(child.from_discrete_action for child in children)
        return _Compiled(
            evaluate=evaluate, constant=None, width=width, from_discrete_action=from_action
        )

    # -- dispatch --------------------------------------------------------------------------------------------

    def compile(self, node: ast.AST) -> _Compiled:
        """Compile one node (and, recursively, its children); the tree's depth was bounded before."""
        handler = self._HANDLERS.get(type(node))
        if handler is not None:
            return handler(self, node)
        if isinstance(node, ast.Attribute):
            return self._refuse_attribute(node)
        message = _REFUSED_NODES.get(type(node), f"{type(node).__name__} is not allowed")
        raise self._error(message, node)

    def _refuse_attribute(self, node: ast.Attribute) -> _Compiled:
        # Point at ".name", not the whole chain, and help someone who wrote numpy-style code.
        value_end = self._map.span(node.value)[1]
        end = self._map.span(node)[1]
        # Start at the dot (after any closing bracket of the value, as in "(1).real").
        dot = self._map.source.rfind(".", value_end, end)
        start = dot if dot >= 0 else value_end
        message = "attribute access is not allowed"
        if node.attr in HELPER_FUNCTIONS:
            message += f"; call {node.attr}(...) directly"
        raise HelperRewardError(message, start, max(start, end))

    def _constant_node(self, node: ast.Constant) -> _Compiled:
        value = node.value
        if isinstance(value, bool):
            return _constant(1.0 if value else 0.0)
        if isinstance(value, int):
            if abs(value) > MAX_INTEGER_LITERAL:
                raise self._error(
                    "integer is too large (the limit is 1e15); write it as a float such as 1e16",
                    node,
                )
            return _constant(float(value))
        if isinstance(value, float):
            if not math.isfinite(value):
                raise self._error("number is too large (it overflows to infinity)", node)
            return _constant(value)
        if isinstance(value, complex):
            raise self._error("complex numbers are not allowed", node)
        if isinstance(value, str | bytes):
            raise self._error("strings are not allowed", node)
        raise self._error(f"{value!r} is not allowed", node)

    def _name(self, node: ast.Name) -> _Compiled:
        name = node.id
        if name.startswith("_"):
            raise self._error(f"names starting with '_' are not allowed ({_shown(name)})", node)
        variable = self._variables.get(name)
        if variable is not None:
            loaded = self._load(*variable)
            if name == "action" and self._discrete_action:
                return dataclasses.replace(loaded, from_discrete_action=True)
            return loaded
        if name in HELPER_FUNCTIONS:
            raise self._error(
                f"'{name}' is a function; call it, e.g. {HELPER_FUNCTIONS[name].signature}", node
            )
        candidates = [*self._variables, *HELPER_FUNCTIONS]
        message = f"unknown name '{_shown(name)}'{_suggestion(name, candidates)}"
        elsewhere = [env_id for env_id in envs_with_variable(name) if env_id != self._env.env_id]
        if elsewhere:
            message += (
                f" ('{name}' is a variable of {', '.join(elsewhere)}, not of {self._env.env_id})"
            )
        separator = " " if message.endswith("?") else ". "
        raise self._error(f"{message}{separator}{self._variables_hint()}", node)

    def _unary(self, node: ast.UnaryOp) -> _Compiled:
        if isinstance(node.op, ast.Invert):
            raise self._error(_REFUSED_OPERATORS[ast.Invert], node)
        operand = self.compile(node.operand)
        if isinstance(node.op, ast.USub):
            return self._elementwise(lambda _ns, x: -x, [operand], node)
        if isinstance(node.op, ast.UAdd):
            return operand
        # ast.Not: elementwise, 1.0 where the operand is zero.
        return self._elementwise(
            lambda ns, x: ns.from_bool(ns.logical_not(ns.truthy(x))), [operand], node
        )

    def _binary(self, node: ast.BinOp) -> _Compiled:
        op = _BINARY_OPERATORS.get(type(node.op))
        if op is None:
            raise self._error(_REFUSED_OPERATORS[type(node.op)], node)
        left = self.compile(node.left)
        right = self.compile(node.right)
        if isinstance(node.op, ast.Pow):
            exponent = right.constant
            if exponent is None:
                raise self._error(
                    "the exponent must be a constant number (e.g. x ** 2); "
                    "for a variable exponent use exp(y * log(x))",
                    node.right,
                )
            if not abs(exponent) <= MAX_EXPONENT:  # also refuses NaN
                raise self._error(
                    f"exponent {exponent:g} is too large; it must be between {-MAX_EXPONENT} "
                    f"and {MAX_EXPONENT}",
                    node.right,
                )
        return self._elementwise(op, [left, right], node)

    def _compare(self, node: ast.Compare) -> _Compiled:
        comparisons = []
        for op in node.ops:
            comparison = _COMPARISONS.get(type(op))
            if comparison is None:
                raise self._error(_REFUSED_OPERATORS[type(op)], node)
            comparisons.append(comparison)
        operands = [self.compile(node.left), *(self.compile(item) for item in node.comparators)]

        # A chain a < b < c means (a < b) and (b < c), each operand evaluated once (as in Python).
        def chain(ns: ArrayNamespace, *values: Any) -> Array:
            result = comparisons[0](values[0], values[1])
            for index in range(1, len(comparisons)):
                result = ns.logical_and(
                    result, comparisons[index](values[index], values[index + 1])
                )
            return ns.from_bool(result)

        return self._elementwise(chain, operands, node)

    def _bool_op(self, node: ast.BoolOp) -> _Compiled:
        operands = [self.compile(value) for value in node.values]
        combine = "logical_and" if isinstance(node.op, ast.And) else "logical_or"

        def boolean(ns: ArrayNamespace, *values: Any) -> Array:
            combine_fn = getattr(ns, combine)
            result = ns.truthy(values[0])
            for value in values[1:]:
                result = combine_fn(result, ns.truthy(value))
            return ns.from_bool(result)

        return self._elementwise(boolean, operands, node)

    def _if_expression(self, node: ast.IfExp) -> _Compiled:
        children = [self.compile(node.test), self.compile(node.body), self.compile(node.orelse)]
        return self._elementwise(_where, children, node)

    def _subscript(self, node: ast.Subscript) -> _Compiled:
        target = node.value
        if not isinstance(target, ast.Name) or target.id not in _INDEXABLE:
            if isinstance(target, ast.Name) and target.id in self._variables:
                message = f"'{target.id}' is one number per step; only obs, action and next_obs can be indexed"
            else:
                message = "only obs, action and next_obs can be indexed (e.g. obs[2])"
            raise self._error(message, node)
        width = self._vector_widths[target.id]
        index = self._constant_index(node.slice)
        if not -width <= index < width:
            if target.id == "action" and self._discrete_action:
                raise self._error(
                    f"index {index} is out of range for action on {self._env.env_id}: a discrete "
                    "action is one number per step, the index of the action taken (action or "
                    "action[0])",
                    node.slice,
                )
            raise self._error(
                f"index {index} is out of range for {target.id} on {self._env.env_id}, which has "
                f"{width} entr{'y' if width == 1 else 'ies'} (valid: 0 to {width - 1}, or -{width} to -1)",
                node.slice,
            )
        return self._load(target.id, index % width)

    def _constant_index(self, node: ast.expr) -> int:
        if isinstance(node, ast.Slice):
            raise self._error(_REFUSED_NODES[ast.Slice], node)
        negative = isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub)
        literal = node.operand if isinstance(node, ast.UnaryOp) and negative else node
        if not isinstance(literal, ast.Constant) or type(literal.value) is not int:
            raise self._error(
                "the index must be a constant integer such as obs[2] or obs[-1]", node
            )
        if abs(literal.value) > MAX_INTEGER_LITERAL:
            raise self._error("index is too large", node)
        return -literal.value if negative else literal.value

    def _call(self, node: ast.Call) -> _Compiled:
        func = node.func
        if not isinstance(func, ast.Name):
            if isinstance(func, ast.Attribute):
                return self._refuse_attribute(func)
            raise self._error("only the listed functions can be called, e.g. abs(x)", func)
        name = func.id
        function = HELPER_FUNCTIONS.get(name)
        if function is None:
            if name in self._variables:
                raise self._error(f"'{name}' is a variable, not a function", func)
            if name.startswith("_"):
                raise self._error(f"names starting with '_' are not allowed ({_shown(name)})", func)
            raise self._error(
                f"unknown function '{_shown(name)}'{_suggestion(name, list(HELPER_FUNCTIONS))}",
                func,
            )
        if node.keywords:
            raise self._error(
                f"keyword arguments are not allowed; call {function.signature}",
                node.keywords[0],
            )
        for argument in node.args:
            if isinstance(argument, ast.Starred):
                raise self._error(_REFUSED_NODES[ast.Starred], argument)
        if len(node.args) not in function.arities:
            expected = " or ".join(str(arity) for arity in function.arities)
            plural = "" if function.arities == (1,) else "s"
            raise self._error(
                f"{name}() takes {expected} argument{plural}: {function.signature} "
                f"(got {len(node.args)})",
                node,
            )
        if name == "rand":
            self.uses_random = True
            return _Compiled(evaluate=_rand, constant=None, width=None)
        arguments = [self.compile(argument) for argument in node.args]
        if name in _UNARY_FUNCTIONS:
            return self._elementwise(_UNARY_FUNCTIONS[name], arguments, node)
        if name == "clip":
            return self._elementwise(_clip, arguments, node)
        if name == "where":
            return self._elementwise(_where, arguments, node)
        if name in ("min", "max") and len(arguments) == 2:
            pairwise = _minimum if name == "min" else _maximum
            return self._elementwise(pairwise, arguments, node)
        return self._reduction(name, arguments[0], node)

    def _reduction(self, name: str, argument: _Compiled, node: ast.Call) -> _Compiled:
        """``sum``/``mean``/``norm``/``min``/``max`` of one vector: one number per step."""
        width = argument.width
        if width is None and argument.from_discrete_action and argument.evaluate is not None:
            # The reduction of what was a vector of one entry: that entry (norm: its length).
            number = argument.evaluate
            if name != "norm":
                return _Compiled(evaluate=number, constant=None, width=None)

            def length(ctx: _EvalContext) -> Array:
                return ctx.ns.abs(number(ctx))

            return _Compiled(evaluate=length, constant=None, width=None)
        if width is None or argument.evaluate is None:
            hint = f" (or {name}(a, b) for two numbers)" if name in ("min", "max") else ""
            examples = (
                "obs or abs(next_obs - obs)"
                if self._discrete_action
                else "obs, action or abs(action)"
            )
            raise self._error(
                f"{name}() of one argument reduces a vector such as {examples}; "
                f"its argument is one number per step{hint}",
                node,
            )
        vector = argument.evaluate
        if name == "sum":

            def evaluate(ctx: _EvalContext) -> Array:
                return ctx.ns.sum_last(vector(ctx))

        elif name == "mean":
            scale = 1.0 / width

            def evaluate(ctx: _EvalContext) -> Array:
                return ctx.ns.sum_last(vector(ctx)) * scale

        elif name == "norm":

            def evaluate(ctx: _EvalContext) -> Array:
                values = vector(ctx)
                return ctx.ns.sqrt(ctx.ns.sum_last(values * values))

        elif name == "max":

            def evaluate(ctx: _EvalContext) -> Array:
                return ctx.ns.max_last(vector(ctx))

        else:

            def evaluate(ctx: _EvalContext) -> Array:
                return ctx.ns.min_last(vector(ctx))

        return _Compiled(evaluate=evaluate, constant=None, width=None)

    _HANDLERS: Mapping[type[ast.AST], Callable[[_Compiler, Any], _Compiled]] = MappingProxyType(
        {
            ast.Constant: _constant_node,
            ast.Name: _name,
            ast.UnaryOp: _unary,
            ast.BinOp: _binary,
            ast.Compare: _compare,
            ast.BoolOp: _bool_op,
            ast.IfExp: _if_expression,
            ast.Subscript: _subscript,
            ast.Call: _call,
        }
    )

    def loaders(self) -> tuple[Loader, ...]:
        return tuple(self._loaders)


def _loader(field: str, column: int | None) -> Loader:
    """Reads ``inputs.<field>`` (or one column of it) in the compute dtype."""
    if column is None:

        def load_field(inputs: HelperInputs, ns: ArrayNamespace) -> Array:
            return ns.asfloat(getattr(inputs, field))

        return load_field

    def load_column(inputs: HelperInputs, ns: ArrayNamespace) -> Array:
        return ns.column(getattr(inputs, field), column)

    return load_column


def _where(ns: ArrayNamespace, condition: Any, a: Any, b: Any) -> Array:
    return ns.where(ns.truthy(condition), a, b)


def _clip(ns: ArrayNamespace, x: Any, low: Any, high: Any) -> Array:
    return ns.minimum(ns.maximum(x, low), high)


def _minimum(ns: ArrayNamespace, a: Any, b: Any) -> Array:
    return ns.minimum(a, b)


def _maximum(ns: ArrayNamespace, a: Any, b: Any) -> Array:
    return ns.maximum(a, b)


def _rand(ctx: _EvalContext) -> Array:
    if ctx.rng is None:
        raise ValueError("this helper reward uses rand(): pass rng=np.random.Generator(...)")
    return ctx.ns.uniform(ctx.rng, ctx.batch_size)


class HelperReward:
    """A compiled helper reward: call it on a numpy batch of transitions for ``(B,)`` rewards.

    Made by :func:`compile_helper_reward` (or :func:`~core.rewards.validate_helper_reward`). Immutable and
    safe to share between threads; it pickles as its source and environment description and recompiles on
    load.
    """

    __slots__ = ("_env", "_evaluate", "_loaders", "_source", "_uses_random")

    def __init__(
        self,
        *,
        source: str,
        env: EnvDescription,
        evaluate: Evaluate,
        loaders: tuple[Loader, ...],
        uses_random: bool,
    ) -> None:
        self._source = source
        self._env = env
        self._evaluate = evaluate
        self._loaders = loaders
        self._uses_random = uses_random

    @property
    def source(self) -> str:
        """The expression as typed."""
        return self._source

    @property
    def env_id(self) -> str:
        """The environment it was compiled for."""
        return self._env.env_id

    @property
    def env(self) -> EnvDescription:
        """The variables it was compiled against."""
        return self._env

    @property
    def uses_random(self) -> bool:
        """Whether it calls ``rand()`` (then every call needs ``rng``)."""
        return self._uses_random

    def __repr__(self) -> str:
        return f"HelperReward({self._source!r}, env_id={self.env_id!r})"

    def __reduce__(
        self,
    ) -> tuple[Callable[[str, EnvDescription], HelperReward], tuple[str, EnvDescription]]:
        return (compile_helper_reward, (self._source, self._env))

    def __call__(
        self, inputs: HelperInputs, *, rng: np.random.Generator | None = None
    ) -> HelperOutput:
        """Evaluate on a batch.

        Args:
            inputs: ``B`` transitions, numpy arrays (see :class:`HelperInputs` for shapes).
            rng: feeds ``rand()``; required when :attr:`uses_random` (a per-run seeded generator keeps runs
                reproducible), ignored otherwise.

        Returns:
            ``(B,)`` float64 values,
            finite and within ``±OUTPUT_BOUND``, with the number of rows replaced and clipped.

        Raises:
            ValueError: malformed inputs (not numpy arrays, wrong shapes) or a missing ``rng``: programming
                errors of the caller, never caused by the expression.
        """
        require_numpy(inputs)
        ns = NUMPY
        inputs, batch_size = _checked_inputs(inputs, self._env)
        if self._uses_random and rng is None:
            raise ValueError("this helper reward uses rand(): pass rng=np.random.Generator(...)")
        with ns.error_state():
            ctx = _EvalContext(ns, [load(inputs, ns) for load in self._loaders], rng, batch_size)
            raw = self._evaluate(ctx)
            values = ns.full(batch_size, raw) if isinstance(raw, float) else raw
            finite = ns.isfinite(values)
            num_nonfinite = batch_size - ns.count(finite)
            if num_nonfinite:
                values = ns.where(finite, values, 0.0)
            num_clipped = ns.count(ns.abs(values) > OUTPUT_BOUND)
            # Always clip: it also makes a fresh array, so the output never aliases the caller's inputs.
            values = ns.clip_symmetric(values, OUTPUT_BOUND)
        return HelperOutput(values=values, num_nonfinite=num_nonfinite, num_clipped=num_clipped)


def _checked_inputs(inputs: HelperInputs, env: EnvDescription) -> tuple[HelperInputs, int]:
    """The inputs with a ``[B]`` discrete action made ``[B, 1]``, and ``B``; ValueError on a bad shape."""
    obs_shape = tuple(inputs.obs.shape)
    if len(obs_shape) != 2 or obs_shape[1] != env.obs_dim:
        raise ValueError(f"obs must be [B, {env.obs_dim}] for {env.env_id}, got {list(obs_shape)}")
    batch_size = obs_shape[0]
    action = inputs.action
    if env.action_dim == 1 and tuple(action.shape) == (batch_size,):
        action = action[:, None]
        inputs = inputs._replace(action=action)
    expected = {
        "action": (batch_size, env.action_dim),
        "next_obs": (batch_size, env.obs_dim),
        "t": (batch_size,),
        "done": (batch_size,),
    }
    for field, shape in expected.items():
        actual = tuple(getattr(inputs, field).shape)
        if actual != shape:
            raise ValueError(f"{field} must be {list(shape)} for {env.env_id}, got {list(actual)}")
    return inputs, batch_size


_MAX_EXAMPLE_LENGTH = 60  # a longer expression is not repeated inside the suggestion


def _needs_reduction(width: int, root: ast.expr, source_map: SourceMap, env: EnvDescription) -> str:
    """The refusal of a vector result: the reductions the language has, and one wrapped around the text.

    ``sum`` suits most vectors (a total penalty such as ``sum(abs(action))``); a vector of comparisons reads
    best as ``max``, 1 when any entry is true. On a continuous env with one action entry, ``action[0]``.
    """
    numbers = f"{width} number{'' if width == 1 else 's'}"
    names = [f"{name}(...)" for name in _REDUCTIONS]
    message = (
        f"the expression gives a vector of {numbers} per step; reduce it to one number with "
        f"{', '.join(names[:-1])} or {names[-1]}"
    )
    if width == 1 and env.action_width == 1 and env.obs_dim != 1:  # only action is 1 wide here
        return f"{message}, or write action[0]: action is a vector of 1 number on {env.env_id}"
    start, end = source_map.span(root)
    text = source_map.source[start:end]
    if "#" in text or "\n" in text or len(text) > _MAX_EXAMPLE_LENGTH:
        return f"{message}, e.g. sum(...) around the whole expression"
    logical = isinstance(root, ast.Compare | ast.BoolOp) or (
        isinstance(root, ast.UnaryOp) and isinstance(root.op, ast.Not)
    )
    if logical:
        return f"{message}, e.g. max({text}) (1 when any entry is true)"
    return f"{message}, e.g. sum({text})"


def compile_helper_reward(source: str, env: EnvDescription) -> HelperReward:
    """Compile a helper-reward expression for one environment's variables.

    Nothing in ``source`` is executed: it is checked (length, characters, nesting), parsed with
    ``ast.parse(mode="eval")``, bounded (node count, depth) and walked against the allow-list of the
    language (see the module docstring), which builds the closures that evaluate it.

    Args:
        source: the expression as the designer typed it (at most 1,000 characters).
        env: the variables of the environment it will run on (``core.envs.registry.describe_env``).

    Returns:
        The compiled helper; compile once, call on every batch.

    Raises:
        HelperRewardError: the expression is not in the language, with the offending span of ``source``.
    """
    source = prescan_source(source)
    source_map = SourceMap(source)
    root = parse_source(source, source_map)
    check_tree_size(root, source_map)
    compiler = _Compiler(env, source_map)
    compiled = compiler.compile(root)
    if compiled.width is not None:
        raise source_map.error(_needs_reduction(compiled.width, root, source_map, env), root)
    evaluate = compiled.evaluate
    if evaluate is None:
        constant = compiled.folded()

        def evaluate(_ctx: _EvalContext) -> float:
            return constant

    return HelperReward(
        source=source,
        env=env,
        evaluate=evaluate,
        loaders=compiler.loaders(),
        uses_random=compiler.uses_random,
    )
