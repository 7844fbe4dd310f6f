"""Typed, located reads of untrusted model-file values.

Every read names the file and the field path in its error (``kr15.yaml: joints[2] (A3).alpha:
expected a number in rad, got 'abc'``), so a bad file never produces a traceback.
"""

from __future__ import annotations

import ast
import math
import operator
from collections.abc import Mapping
from typing import Any, NoReturn

import yaml

from ident.errors import ModelError

_OPS = {ast.Add: operator.add, ast.Sub: operator.sub, ast.Mult: operator.mul, ast.Div: operator.truediv}
_NAMES = {"pi": math.pi}


def _eval_expression(node: ast.AST) -> float:
    if isinstance(node, ast.Expression):
        return _eval_expression(node.body)
    if isinstance(node, ast.Constant) and isinstance(node.value, (int, float)) and not isinstance(node.value, bool):
        return float(node.value)
    if isinstance(node, ast.Name) and node.id in _NAMES:
        return _NAMES[node.id]
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
        value = _eval_expression(node.operand)
        return -value if isinstance(node.op, ast.USub) else value
    if isinstance(node, ast.BinOp) and type(node.op) in _OPS:
        return _OPS[type(node.op)](_eval_expression(node.left), _eval_expression(node.right))
    raise ValueError("not an arithmetic expression of numbers and pi")


def read_yaml(file: str) -> Any:
    """Parse a YAML file, turning every syntax or encoding problem into a one-line ModelError."""
    try:
        with open(file, encoding="utf-8") as fh:
            data = yaml.safe_load(fh)
    except yaml.reader.ReaderError as exc:
        raise ModelError(
            f"{file}: not valid YAML text: character {exc.character!r} at position {exc.position} is not allowed; remove it"
        ) from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        problem = " ".join(str(getattr(exc, "problem", None) or exc).split())
        raise ModelError(f"{file}: not valid YAML{where} ({problem}); fix the syntax") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ModelError(f"{file}: cannot read the file as UTF-8 text ({exc})") from None
    return data


class Fields:
    """Reader of one mapping in a model file, with the location used in errors.

    Parameters
    ----------
    data
        The mapping to read from.
    file
        Name of the file, for messages.
    where
        Dotted path of ``data`` inside the file (empty for the top level).
    """

    def __init__(self, data: Any, file: str, where: str = "") -> None:
        self.file = file
        self.where = where
        if not isinstance(data, Mapping):
            self.fail(where or "top level", f"expected a mapping of fields, got {_kind(data)}")
        self.data: Mapping[str, Any] = data

    def fail(self, field: str, message: str) -> NoReturn:
        """Raise a :class:`ModelError` located at ``field``."""
        raise ModelError(f"{self.file}: {field}: {message}")

    def path(self, key: str) -> str:
        """Full path of ``key`` for messages."""
        return f"{self.where}.{key}" if self.where else key

    def has(self, key: str) -> bool:
        """Whether ``key`` is present (and not null)."""
        return self.data.get(key) is not None

    def require(self, key: str, expected: str) -> Any:
        """Raw value of a mandatory field."""
        if not self.has(key):
            self.fail(self.path(key), f"missing; expected {expected}")
        return self.data[key]

    def number(self, key: str, unit: str, default: float | None = None, minimum: float | None = None,
               positive: bool = False) -> float:
        """A finite number (or arithmetic expression with ``pi``)."""
        if not self.has(key):
            if default is None:
                self.fail(self.path(key), f"missing; expected a number in {unit}")
            return float(default)  # type: ignore[arg-type]
        value = to_number(self.data[key], self.file, self.path(key), unit)
        if minimum is not None and value < minimum:
            self.fail(self.path(key), f"must be ≥ {minimum:g} {unit}, got {value:g}")
        if positive and value <= 0:
            self.fail(self.path(key), f"must be > 0 {unit}, got {value:g}")
        return value

    def optional_number(self, key: str, unit: str, positive: bool = False) -> float | None:
        """A number, or ``None`` if absent."""
        return self.number(key, unit, positive=positive) if self.has(key) else None

    def vector(self, key: str, length: int, unit: str, default: list[float] | None = None) -> list[float]:
        """A list of ``length`` numbers."""
        if not self.has(key):
            if default is None:
                self.fail(self.path(key), f"missing; expected a list of {length} numbers in {unit}")
            return list(default)  # type: ignore[arg-type]
        value = self.data[key]
        if not isinstance(value, (list, tuple)) or len(value) != length:
            self.fail(self.path(key), f"expected a list of {length} numbers in {unit}, got {_kind(value)}")
        return [to_number(v, self.file, f"{self.path(key)}[{i}]", unit) for i, v in enumerate(value)]

    def string(self, key: str, default: str | None = None, choices: tuple[str, ...] | None = None) -> str:
        """A non-empty string, optionally one of ``choices``."""
        if not self.has(key):
            if default is None:
                self.fail(self.path(key), "missing; expected " + (f"one of {list(choices)}" if choices else "a string"))
            return default  # type: ignore[return-value]
        value = self.data[key]
        if isinstance(value, bool) or not isinstance(value, (str, int, float)) or str(value).strip() == "":
            self.fail(self.path(key), f"expected a string, got {_kind(value)}")
        text = str(value)
        if choices is not None and text not in choices:
            self.fail(self.path(key), f"expected one of {list(choices)}, got {text!r}")
        return text

    def boolean(self, key: str, default: bool) -> bool:
        """A true/false flag."""
        if not self.has(key):
            return default
        value = self.data[key]
        if not isinstance(value, bool):
            self.fail(self.path(key), f"expected true or false, got {_kind(value)}")
        return value

    def sub(self, key: str, label: str | None = None) -> Fields | None:
        """Reader of a nested mapping, or ``None`` if absent."""
        if not self.has(key):
            return None
        return Fields(self.data[key], self.file, label or self.path(key))

    def unknown(self, allowed: set[str]) -> None:
        """Reject keys outside ``allowed`` (catches typos such as ``aplha``)."""
        extra = [str(k) for k in self.data if k not in allowed]
        if extra:
            self.fail(self.path(extra[0]), f"unknown field; allowed fields are {sorted(allowed)}")


def to_number(value: Any, file: str, where: str, unit: str) -> float:
    """Convert a YAML/XML value to a finite float or raise a located :class:`ModelError`."""
    if isinstance(value, bool):
        raise ModelError(f"{file}: {where}: expected a number in {unit}, got {_shown(value)}")
    if isinstance(value, (int, float)):
        try:
            number = float(value)
        except OverflowError:
            raise ModelError(f"{file}: {where}: {value!r} is out of range; expected a number in {unit}") from None
    elif isinstance(value, str):
        try:
            number = _eval_expression(ast.parse(value.strip(), mode="eval"))
        except (SyntaxError, ValueError, ZeroDivisionError, OverflowError, RecursionError, MemoryError):
            raise ModelError(
                f"{file}: {where}: expected a number in {unit} (or an expression like 'pi/2'), got {_shown(value)}"
            ) from None
    else:
        raise ModelError(f"{file}: {where}: expected a number in {unit}, got {_kind(value)}")
    if not math.isfinite(number):
        raise ModelError(f"{file}: {where}: expected a finite number in {unit}, got {_shown(value)}")
    return number


def _kind(value: Any) -> str:
    if isinstance(value, Mapping):
        return "a mapping"
    if isinstance(value, (list, tuple)):
        return f"a list of {len(value)}"
    if value is None:
        return "nothing"
    return _shown(value)


def _shown(value: Any, most: int = 60) -> str:
    """``repr(value)``, cut to about ``most`` characters: a whole file read as one string (a log
    given as a model file) must not become the error line."""
    text = repr(value)
    return text if len(text) <= most else f"{text[:most]}... ({len(str(value))} characters)"
