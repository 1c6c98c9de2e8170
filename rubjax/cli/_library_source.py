"""The library's defaults, read from its source files without importing them.

The command line builds its parser before JAX is imported (a bad option is
answered at once), yet its options have the defaults of the library
functions they set, never repeated. So the defaults are read from the
source: the function's (or the dataclass's) definition is found in the
module's syntax tree, and each default is evaluated as a literal, following
the names of module-level constants (the module's own, or imported from
another rubjax module) and plain arithmetic (`1 / 3`, `-1.0`). A default
that is not such a value (a call, `RK4()`) is left out, so that an option
reading it fails loudly where it is declared. `tests/test_cli.py` compares
every default read here with the imported library's (`inspect.signature`,
`dataclasses.fields`).
"""

from __future__ import annotations

import ast
import functools
import math
import operator
from pathlib import Path

__all__ = ["READ", "class_field_defaults", "function_defaults"]

#: the root of the package whose source is read (`rubjax/`)
_PACKAGE = Path(__file__).resolve().parents[1]

#: every "module:name" read so far, function or class (for the test that
#: compares them with the imported library)
READ: set[str] = set()

_BINARY = {
    ast.Add: operator.add,
    ast.Sub: operator.sub,
    ast.Mult: operator.mul,
    ast.Div: operator.truediv,
    ast.FloorDiv: operator.floordiv,
    ast.Pow: operator.pow,
    ast.Mod: operator.mod,
}
_UNARY = {ast.USub: operator.neg, ast.UAdd: operator.pos, ast.Not: operator.not_}


class _NotALiteral(Exception):
    """A default expression that is not a literal, a constant or arithmetic."""


def _path(module: str) -> Path:
    """The source file of the rubjax module `module` (a dotted name)."""
    root, *parts = module.split(".")
    if root != _PACKAGE.name:
        raise ValueError(f"not a module of {_PACKAGE.name}: {module!r}")
    base = _PACKAGE.joinpath(*parts)
    return base / "__init__.py" if base.is_dir() else base.with_suffix(".py")


@functools.cache
def _tree(module: str) -> ast.Module:
    return ast.parse(_path(module).read_text(encoding="utf-8"))


def _absolute(module: str, node: ast.ImportFrom) -> str:
    """The module an `ImportFrom` in `module` imports from, as a dotted name."""
    if not node.level:
        return node.module or ""
    package = (
        module if _path(module).name == "__init__.py" else module.rpartition(".")[0]
    )
    parts = package.split(".")
    parts = parts[: len(parts) - node.level + 1]
    return ".".join(parts + ([node.module] if node.module else []))


def _definition(module: str, name: str):
    """The last top-level statement of `module` that binds `name`."""
    found = None
    for stmt in _tree(module).body:
        if isinstance(stmt, ast.FunctionDef | ast.ClassDef) and stmt.name == name:
            found = stmt
        elif isinstance(stmt, ast.Assign) and any(
            isinstance(t, ast.Name) and t.id == name for t in stmt.targets
        ):
            found = stmt
        elif (
            isinstance(stmt, ast.AnnAssign)
            and isinstance(stmt.target, ast.Name)
            and stmt.target.id == name
            and stmt.value is not None
        ):
            found = stmt
        elif isinstance(stmt, ast.ImportFrom):
            for alias in stmt.names:
                if (alias.asname or alias.name) == name:
                    found = (_absolute(module, stmt), alias.name)
    if found is None:
        raise _NotALiteral(f"{module} does not define {name}")
    if isinstance(found, tuple):  # imported: follow it to its module
        source, original = found
        if not source.startswith(_PACKAGE.name + "."):
            raise _NotALiteral(f"{name} comes from outside rubjax ({source})")
        return _definition(source, original)
    return module, found


def _constant(module: str, name: str):
    where, stmt = _definition(module, name)
    if not isinstance(stmt, ast.Assign | ast.AnnAssign):
        raise _NotALiteral(f"{name} is not a constant")
    return _value(where, stmt.value)


def _value(module: str, node: ast.expr):
    """The value of the default expression `node`, in the scope of `module`."""
    if isinstance(node, ast.Constant):
        return node.value
    if isinstance(node, ast.Tuple | ast.List | ast.Set):
        items = []
        for item in node.elts:
            if isinstance(item, ast.Starred):
                items.extend(_value(module, item.value))
            else:
                items.append(_value(module, item))
        kind = {ast.Tuple: tuple, ast.List: list, ast.Set: set}[type(node)]
        return kind(items)
    if isinstance(node, ast.Dict) and None not in node.keys:
        return {
            _value(module, k): _value(module, v)
            for k, v in zip(node.keys, node.values, strict=True)
        }
    if isinstance(node, ast.UnaryOp) and type(node.op) in _UNARY:
        return _UNARY[type(node.op)](_value(module, node.operand))
    if isinstance(node, ast.BinOp) and type(node.op) in _BINARY:
        left, right = _value(module, node.left), _value(module, node.right)
        return _BINARY[type(node.op)](left, right)
    if isinstance(node, ast.Name):
        return _constant(module, node.id)
    if (
        isinstance(node, ast.Attribute)
        and isinstance(node.value, ast.Name)
        and node.value.id == "math"
        and isinstance(getattr(math, node.attr, None), float)
    ):
        return getattr(math, node.attr)  # math.inf, math.pi
    raise _NotALiteral(ast.unparse(node))


def _spec(spec: str) -> tuple[str, str]:
    module, _, name = spec.partition(":")
    if not name:
        raise ValueError(f"expected 'module:name', got {spec!r}")
    READ.add(spec)
    return module, name


def function_defaults(spec: str) -> dict[str, object]:
    """The defaults of the parameters of the function `spec` ("module:name").

    The same as `inspect.signature`'s, for the defaults that are literal
    values (those that are not are left out).
    """
    module, name = _spec(spec)
    where, fn = _definition(module, name)
    if not isinstance(fn, ast.FunctionDef):
        raise ValueError(f"{spec} is not a function defined by 'def'")
    args = fn.args
    positional = [*args.posonlyargs, *args.args]
    pairs = [
        *zip(
            positional[len(positional) - len(args.defaults) :],
            args.defaults,
            strict=True,
        ),
        *(
            (a, d)
            for a, d in zip(args.kwonlyargs, args.kw_defaults, strict=True)
            if d is not None
        ),
    ]
    out = {}
    for arg, default in pairs:
        try:
            out[arg.arg] = _value(where, default)
        except _NotALiteral:
            pass
    return out


def _field_default(module: str, node: ast.expr):
    """A field's default: the value, or `default=` of `eqx.field(...)` (or of
    a module-level helper whose first parameter is `default`)."""
    if isinstance(node, ast.Call):
        for kw in node.keywords:
            if kw.arg == "default":
                return _value(module, kw.value)
        if isinstance(node.func, ast.Name) and node.args:
            where, helper = _definition(module, node.func.id)
            params = getattr(getattr(helper, "args", None), "args", [])
            if params and params[0].arg == "default":
                return _value(where, node.args[0])
        raise _NotALiteral(ast.unparse(node))
    return _value(module, node)


def _fields(module: str, name: str) -> dict[str, object]:
    """The defaulted fields of the class `name` and of its rubjax bases."""
    where, cls = _definition(module, name)
    if not isinstance(cls, ast.ClassDef):
        raise ValueError(f"{module}:{name} is not a class")
    out: dict[str, object] = {}
    for base in cls.bases:  # the bases' fields first, as dataclasses order them
        if isinstance(base, ast.Name):
            try:
                out.update(_fields(where, base.id))
            except _NotALiteral:  # a base from outside rubjax (eqx.Module)
                pass
    for stmt in cls.body:
        if not (isinstance(stmt, ast.AnnAssign) and isinstance(stmt.target, ast.Name)):
            continue
        if "ClassVar" in ast.unparse(stmt.annotation):
            continue
        field = stmt.target.id
        out.pop(field, None)
        if stmt.value is not None:
            try:
                out[field] = _field_default(where, stmt.value)
            except _NotALiteral:
                pass
    return out


def class_field_defaults(spec: str) -> dict[str, object]:
    """The defaults of the fields of the dataclass (equinox Module) `spec`
    ("module:name"), as `dataclasses.fields` gives them (literal ones only)."""
    return _fields(*_spec(spec))
