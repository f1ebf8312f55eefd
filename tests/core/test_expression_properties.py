"""Property tests: whatever the text, the compiler raises HelperRewardError or returns a helper whose outputs
honour the contract, and it answers quickly.

Three generators: arbitrary text, soups of the language's own tokens (which often parse), and random syntax
trees from a small grammar that mixes the language with constructs it refuses, printed with ``ast.unparse``.
"""

from __future__ import annotations

import ast
import time

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from core.envs.registry import describe_env
from core.rewards import OUTPUT_BOUND, HelperInputs, HelperRewardError, compile_helper_reward

PER_EXAMPLE_BUDGET_S = 0.2
"""Compile plus one evaluation, per example; generous for a loaded 2-core machine (typical: < 1 ms)."""

PROPERTY_SETTINGS = settings(
    max_examples=250,
    deadline=None,  # timed by hand below, with a bound that tolerates a shared machine
    database=None,  # no .hypothesis directory in the working tree
    suppress_health_check=[HealthCheck.too_slow],
)

ENVS = {env_id: describe_env(env_id) for env_id in ("CartPole-v1", "Hopper-v5")}
BATCHES = {
    env_id: HelperInputs(
        obs=np.random.default_rng(0).normal(size=(16, env.obs_dim)),
        action=np.random.default_rng(1).uniform(-1, 1, size=(16, env.action_dim)),
        next_obs=np.random.default_rng(2).normal(size=(16, env.obs_dim)),
        t=np.arange(16, dtype=np.float64),
        done=(np.arange(16) % 5 == 4).astype(np.float64),
    )
    for env_id, env in ENVS.items()
}


def check_source(source: str, env_id: str) -> None:
    """The property: only HelperRewardError, valid offsets, a safe output when accepted, quickly.

    "Quickly" is timed twice when the first time is over budget: a scheduler hiccup or a garbage collection on
    a loaded machine does not repeat (Hypothesis itself reported such a failure as flaky), unbounded work does.
    """
    elapsed = _checked_seconds(source, env_id)
    if elapsed >= PER_EXAMPLE_BUDGET_S:
        elapsed = _checked_seconds(source, env_id)
    assert elapsed < PER_EXAMPLE_BUDGET_S, f"{elapsed * 1e3:.0f} ms for {source[:80]!r}"


def _checked_seconds(source: str, env_id: str) -> float:
    start = time.perf_counter()
    refusal: HelperRewardError | None = None
    try:
        helper = compile_helper_reward(source, ENVS[env_id])
    except HelperRewardError as error:
        refusal = error
    if refusal is not None:
        assert refusal.message
        if len(source) <= 1000:
            assert 0 <= refusal.offset <= refusal.end_offset <= len(source), (refusal, source)
    else:
        batch = BATCHES[env_id]
        output = helper(batch, rng=np.random.default_rng(0))
        assert output.values.shape == (16,)
        assert output.values.dtype == np.float64
        assert np.all(np.isfinite(output.values))
        assert np.all(np.abs(output.values) <= OUTPUT_BOUND)
        assert 0 <= output.num_nonfinite <= 16 and 0 <= output.num_clipped <= 16
    return time.perf_counter() - start


# -- arbitrary text and token soups -------------------------------------------------------------------------

NEAR_MISS_CHARS = st.sampled_from(
    [
        *"abcdefghijklmnopqrstuvwxyz_ABCXYZ0123456789+-*/%()[]{}.,:;<>=!&|^~@ '\"#\\\n\t\r",
        "θ",
        "\x00",
        "é",
    ]
)

TOKENS = [
    *(
        "x",
        "theta",
        "theta_dot",
        "next_theta",
        "torso_z",
        "obs",
        "action",
        "next_obs",
        "t",
        "done",
        "q",
    ),
    *(
        "abs",
        "sqrt",
        "exp",
        "log",
        "sin",
        "tanh",
        "sign",
        "clip",
        "where",
        "min",
        "max",
        "mean",
        "sum",
    ),
    *(
        "norm",
        "rand",
        "open",
        "eval",
        "__class__",
        "__import__",
        "_",
        "lambda",
        "for",
        "in",
        "if",
        "else",
    ),
    *(
        "and",
        "or",
        "not",
        "is",
        "None",
        "True",
        "0",
        "1",
        "2",
        "-1",
        "0.05",
        "1e3",
        "1e999",
        "17",
        "99",
    ),
    *(
        "+",
        "-",
        "*",
        "/",
        "**",
        "//",
        "%",
        "<",
        "<=",
        ">",
        ">=",
        "==",
        "!=",
        ":=",
        ".",
        ",",
        ":",
        "*",
    ),
    *("(", ")", "[", "]", "{", "}", "'s'", "#", "\n"),
]


@PROPERTY_SETTINGS
@given(source=st.text(NEAR_MISS_CHARS, max_size=120) | st.text(max_size=60))
def test_random_text_only_ever_raises_helper_reward_error(source: str) -> None:
    check_source(source, "CartPole-v1")


@PROPERTY_SETTINGS
@given(
    tokens=st.lists(st.sampled_from(TOKENS), min_size=1, max_size=25),
    env_id=st.sampled_from(list(ENVS)),
)
def test_token_soup_only_ever_raises_helper_reward_error(tokens: list[str], env_id: str) -> None:
    check_source(" ".join(tokens), env_id)


# -- random syntax trees ------------------------------------------------------------------------------------

NAMES = [
    "x",
    "theta",
    "torso_z",
    "next_theta",
    "t",
    "done",
    "obs",
    "action",
    "next_obs",
    "abs",
    "q",
    "_x",
]
FUNCTIONS = [
    "abs",
    "sqrt",
    "exp",
    "log",
    "tanh",
    "sign",
    "clip",
    "where",
    "min",
    "max",
    "mean",
    "sum",
]
FUNCTIONS += ["norm", "rand", "open", "getattr", "unknown"]
BINARY = [
    ast.Add,
    ast.Sub,
    ast.Mult,
    ast.Div,
    ast.Pow,
    ast.Mod,
    ast.FloorDiv,
    ast.BitXor,
    ast.MatMult,
]
UNARY = [ast.USub, ast.UAdd, ast.Not, ast.Invert]
COMPARE = [ast.Lt, ast.LtE, ast.Gt, ast.GtE, ast.Eq, ast.NotEq, ast.In, ast.Is]

constants = st.one_of(
    st.integers(-20, 20),
    st.integers(-(10**20), 10**20),
    st.floats(allow_nan=False, allow_infinity=False, width=32),
    st.sampled_from([0.0, 0.5, 1e300, True, False, None, 1j]),
)
leaves = st.one_of(
    constants.map(lambda value: ast.Constant(value=value)),
    st.sampled_from(NAMES).map(lambda name: ast.Name(id=name, ctx=ast.Load())),
    st.tuples(st.sampled_from(["obs", "action", "next_obs", "x"]), st.integers(-13, 13)).map(
        lambda pair: ast.Subscript(
            value=ast.Name(id=pair[0], ctx=ast.Load()),
            slice=ast.Constant(value=pair[1]),
            ctx=ast.Load(),
        )
    ),
)


def _name(name: str) -> ast.Name:
    return ast.Name(id=name, ctx=ast.Load())


def _call(name: str, *args: ast.expr) -> ast.Call:
    return ast.Call(func=_name(name), args=list(args), keywords=[])


def _extend(children: st.SearchStrategy[ast.expr]) -> st.SearchStrategy[ast.expr]:
    return st.one_of(
        st.builds(
            ast.BinOp,
            left=children,
            op=st.sampled_from(BINARY).map(lambda op: op()),
            right=children,
        ),
        st.builds(ast.UnaryOp, op=st.sampled_from(UNARY).map(lambda op: op()), operand=children),
        st.builds(
            lambda left, pairs: ast.Compare(
                left=left, ops=[op() for op, _ in pairs], comparators=[c for _, c in pairs]
            ),
            children,
            st.lists(st.tuples(st.sampled_from(COMPARE), children), min_size=1, max_size=3),
        ),
        st.builds(
            lambda op, values: ast.BoolOp(op=op(), values=values),
            st.sampled_from([ast.And, ast.Or]),
            st.lists(children, min_size=2, max_size=3),
        ),
        st.builds(ast.IfExp, test=children, body=children, orelse=children),
        st.builds(
            lambda name, args: ast.Call(
                func=ast.Name(id=name, ctx=ast.Load()), args=args, keywords=[]
            ),
            st.sampled_from(FUNCTIONS),
            st.lists(children, max_size=3),
        ),
        st.builds(
            lambda value, attr: ast.Attribute(value=value, attr=attr, ctx=ast.Load()),
            children,
            st.sampled_from(["real", "__class__"]),
        ),
        st.builds(
            lambda value: ast.Subscript(value=value, slice=ast.Constant(value=0), ctx=ast.Load()),
            children,
        ),
        st.lists(children, max_size=2).map(lambda elts: ast.Tuple(elts=elts, ctx=ast.Load())),
        st.builds(
            lambda name, value: ast.Call(
                func=_name(name), args=[], keywords=[ast.keyword(arg="x", value=value)]
            ),
            st.sampled_from(FUNCTIONS),
            children,
        ),
        st.builds(
            lambda name, value: ast.Call(
                func=_name(name), args=[ast.Starred(value=value, ctx=ast.Load())], keywords=[]
            ),
            st.sampled_from(FUNCTIONS),
            children,
        ),
        st.builds(
            lambda value, lower: ast.Subscript(
                value=value, slice=ast.Slice(lower=lower), ctx=ast.Load()
            ),
            children,
            children,
        ),
    )


# The language only, with names every environment has: most of these trees compile.
valid_leaves = st.one_of(
    st.one_of(st.integers(-5, 5), st.floats(-10, 10, width=32)).map(
        lambda value: ast.Constant(value=value)
    ),
    st.sampled_from(["t", "done"]).map(_name),
    st.sampled_from(["obs", "action", "next_obs"]).map(
        lambda name: ast.Subscript(value=_name(name), slice=ast.Constant(value=0), ctx=ast.Load())
    ),
    st.tuples(
        st.sampled_from(["mean", "sum", "norm", "max", "min"]),
        st.sampled_from(["obs", "action", "next_obs"]),
    ).map(lambda pair: _call(pair[0], _name(pair[1]))),
    st.just(_call("rand")),
)


def _valid_extend(children: st.SearchStrategy[ast.expr]) -> st.SearchStrategy[ast.expr]:
    return st.one_of(
        st.builds(
            ast.BinOp,
            left=children,
            op=st.sampled_from([ast.Add, ast.Sub, ast.Mult, ast.Div]).map(lambda op: op()),
            right=children,
        ),
        st.builds(
            lambda base, exponent: ast.BinOp(
                left=base, op=ast.Pow(), right=ast.Constant(value=exponent)
            ),
            children,
            st.integers(-3, 3) | st.sampled_from([0.5, 16]),
        ),
        st.builds(
            ast.UnaryOp,
            op=st.sampled_from([ast.USub, ast.UAdd, ast.Not]).map(lambda op: op()),
            operand=children,
        ),
        st.builds(
            lambda left, pairs: ast.Compare(
                left=left, ops=[op() for op, _ in pairs], comparators=[c for _, c in pairs]
            ),
            children,
            st.lists(st.tuples(st.sampled_from(COMPARE[:6]), children), min_size=1, max_size=3),
        ),
        st.builds(
            lambda op, values: ast.BoolOp(op=op(), values=values),
            st.sampled_from([ast.And, ast.Or]),
            st.lists(children, min_size=2, max_size=3),
        ),
        st.builds(ast.IfExp, test=children, body=children, orelse=children),
        st.builds(
            lambda name, arg: _call(name, arg), st.sampled_from(list(FUNCTIONS[:6])), children
        ),
        st.builds(
            lambda name, a, b, c: _call(name, a, b, c),
            st.sampled_from(["clip", "where"]),
            children,
            children,
            children,
        ),
        st.builds(
            lambda name, a, b: _call(name, a, b),
            st.sampled_from(["min", "max"]),
            children,
            children,
        ),
    )


valid_expressions = st.recursive(valid_leaves, _valid_extend, max_leaves=25)
expressions = st.one_of(
    valid_expressions,
    st.recursive(
        leaves | valid_leaves,
        lambda children: _valid_extend(children) | _valid_extend(children) | _extend(children),
        max_leaves=30,
    ),
)


@PROPERTY_SETTINGS
@given(tree=expressions, env_id=st.sampled_from(list(ENVS)))
def test_random_syntax_trees_only_ever_raise_helper_reward_error(
    tree: ast.expr, env_id: str
) -> None:
    source = ast.unparse(ast.fix_missing_locations(ast.Expression(body=tree)))
    check_source(source, env_id)


def test_random_trees_of_the_language_mostly_compile() -> None:
    """The tree generator is worth its time only if many trees are accepted and evaluated."""
    accepted = 0
    examples = 0

    @settings(max_examples=150, deadline=None, database=None)
    @given(tree=valid_expressions)
    def count(tree: ast.expr) -> None:
        nonlocal accepted, examples
        examples += 1
        try:
            compile_helper_reward(
                ast.unparse(ast.fix_missing_locations(ast.Expression(body=tree))), ENVS["Hopper-v5"]
            )
        except HelperRewardError:
            return
        accepted += 1

    count()
    assert accepted >= examples // 2, f"only {accepted} of {examples} random trees compiled"
