"""The kernel's compiled callers pass no literal integers to compiled callees (but where the
specialisation is wanted): numba compiles a jitted callee once for every distinct literal value
it is called with from compiled code (a literal ``1`` for the estimator loop in ``scan`` cost a
second ~30-s compile of the whole loop; docs/performance.md, "The kernel's compile"). Read from
the source, so that a regression fails here rather than as a minute more of every fresh install's
compile."""

import ast
from pathlib import Path

import wind_node.physics.kernel as kernel_module

# (callee, argument position) where a literal is meant: none (the batch walk's columns come as
# a tuple, whose length is part of its type)
LITERAL_WANTED: set[tuple[str, int]] = set()
JIT = {"jit", "exact_jit"}  # compiled functions called as functions (not inlined in numba's IR)
ALL_JIT = JIT | {"inline", "exact_inline"}


def _decorated(tree: ast.Module, names: set[str]) -> dict[str, ast.FunctionDef]:
    out = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef):
            for d in node.decorator_list:
                if isinstance(d, ast.Name) and d.id in names:
                    out[node.name] = node
    return out


def _int_literal(node: ast.expr) -> bool:
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
        node = node.operand
    return isinstance(node, ast.Constant) and type(node.value) is int


def literal_calls(source: str) -> list[str]:
    """'caller -> callee(arg N = value)' for every literal integer a compiled function passes to a
    compiled (not inlined) callee, but the wanted ones."""
    tree = ast.parse(source)
    callers = _decorated(tree, ALL_JIT)
    callees = set(_decorated(tree, JIT))
    found = []
    for name, fn in callers.items():
        for call in ast.walk(fn):
            if not (
                isinstance(call, ast.Call) and isinstance(call.func, ast.Name) and call.func.id in callees
            ):
                continue
            for i, arg in enumerate(call.args):
                if _int_literal(arg) and (call.func.id, i) not in LITERAL_WANTED:
                    found.append(f"{name} -> {call.func.id}(arg {i} = {ast.unparse(arg)})")
    return found


def test_no_literal_integer_reaches_a_compiled_callee():
    source = Path(kernel_module.__file__).read_text(encoding="utf-8")
    assert literal_calls(source) == []


def test_the_check_finds_a_literal():
    # the shape of the old scan: the estimator loop called with a literal sample count
    source = (
        "@jit\ndef kernel(F, I, m):\n    return m\n\n"
        "@exact_jit\ndef scan(F, I):\n    return kernel(F, I, 1) + kernel(F, I, np.int64(1))\n\n"
        "@exact_jit\ndef _walk_rows(t, H, n, rows, u, H2, rows2, g, A, a0, a2, ok):\n    return 0\n\n"
        "@exact_jit\ndef align_batch(t):\n    return _walk_rows(t, t, 1, 6, t, t, 3, 0.1, t, 0, -2, t)\n"
    )
    assert literal_calls(source) == [
        "scan -> kernel(arg 2 = 1)",
        "align_batch -> _walk_rows(arg 2 = 1)",
        "align_batch -> _walk_rows(arg 3 = 6)",
        "align_batch -> _walk_rows(arg 6 = 3)",
        "align_batch -> _walk_rows(arg 9 = 0)",
        "align_batch -> _walk_rows(arg 10 = -2)",
    ]
