"""Controllers as TOML files: read (``tomllib``), validate with line-numbered errors, write.

File layout (the shipped ``evslip/data/paper_controller.toml`` is a complete example)::

    name = "paper"
    defuzzification = "centroid"        # or "discrete-centroid"

    [inputs.edge]                       # one table per input, in order
    range = [0.0, 150.0]
    points = 1001                       # optional, default 1001
    unit = "events"                     # optional

    [inputs.edge.sets]                  # shape: triangle (a, b, c), trapezoid (a, b, c, d),
    S = { shape = "triangle", params = [0.0, 0.0, 75.0] }   # gaussian (mean, sigma)

    [output.force]                      # exactly one output variable
    range = [0.0, 100.0]
    [output.force.sets]
    VS = { shape = "gaussian", params = [0.0, 10.6] }

    [[rules]]
    if = "edge is S and corner is S"    # clauses joined by 'and' or 'or'; 'is not' negates
    then = "force is VS"

Every problem raises :class:`~evslip.errors.ConfigError` with the file, the 1-based line of the
offending key (found in the file text, since ``tomllib`` reports no positions) and what is wrong.
"""

from __future__ import annotations

import json
import math
import os
import re
import tomllib
from importlib import resources
from pathlib import Path

import numpy as np

from evslip.control.engine import (
    DEFAULT_UNIVERSE_POINTS,
    DEFUZZIFICATION_METHODS,
    MAX_POINTS,
    ControllerSpec,
    FuzzyController,
    FuzzySet,
    Variable,
    check_clause,
)
from evslip.control.membership import SHAPES, make_membership
from evslip.control.rules import Rule, check_name, parse_condition
from evslip.errors import ConfigError

TOP_KEYS = ("name", "description", "defuzzification", "inputs", "output", "rules")
VARIABLE_KEYS = ("range", "points", "unit", "sets")
SET_KEYS = ("shape", "params")
RULE_KEYS = ("if", "then")

_BARE = r"[A-Za-z0-9_-]+"
_QUOTED = r'"(?:[^"\\]|\\.)*"|' + r"'[^']*'"
_KEY_PART = rf"(?:{_BARE}|{_QUOTED})"
_KEY_RE = re.compile(rf"\s*({_KEY_PART}(?:\s*\.\s*{_KEY_PART})*)\s*=")
_HEADER_RE = re.compile(rf"\s*(\[\[?)\s*({_KEY_PART}(?:\s*\.\s*{_KEY_PART})*)\s*\]\]?")
_TOML_ERR_LINE = re.compile(r"at line (\d+)")


def _split_key(key: str) -> tuple[str, ...]:
    parts = re.findall(_KEY_PART, key)
    return tuple(p[1:-1] if p[:1] in "\"'" else p for p in parts)


def _strip_comment(line: str) -> str:
    quote = None
    for i, ch in enumerate(line):
        if quote:
            if ch == quote:
                quote = None
        elif ch in "\"'":
            quote = ch
        elif ch == "#":
            return line[:i]
    return line


class KeyLocator:
    """Line numbers of the keys of a TOML text: ``line(("inputs", "edge", "range"))``.

    Array-of-table entries are indexed (``("rules", 2, "if")``). A path that is not written
    explicitly (a key inside an inline table) maps to its nearest written ancestor.
    """

    def __init__(self, text: str) -> None:
        self.lines: dict[tuple, int] = {}
        table: tuple = ()
        array_counts: dict[tuple, int] = {}
        depth = 0
        for lineno, raw in enumerate(text.splitlines(), start=1):
            line = _strip_comment(raw)
            if depth > 0:  # continuation of a multi-line array
                depth += line.count("[") - line.count("]")
                continue
            header = _HEADER_RE.match(line)
            if header and not _KEY_RE.match(line):
                path = _split_key(header.group(2))
                if header.group(1) == "[[":
                    n = array_counts.get(path, 0)
                    array_counts[path] = n + 1
                    self.lines.setdefault(path, lineno)
                    path = path + (n,)
                table = path
                for n in range(1, len(table) + 1):  # implicit parent tables start here too
                    self.lines.setdefault(table[:n], lineno)
                continue
            key = _KEY_RE.match(line)
            if key:
                full = table + _split_key(key.group(1))
                self.lines.setdefault(full, lineno)
                rest = line[key.end():]
                # keys of an inline table on the same line
                if rest.lstrip().startswith("{"):
                    for inner in re.finditer(rf"[{{,]\s*({_KEY_PART})\s*=", rest):
                        self.lines.setdefault(full + _split_key(inner.group(1)), lineno)
                depth = max(0, rest.count("[") - rest.count("]"))

    def line(self, path: tuple) -> int | None:
        path = tuple(path)
        while path:
            if path in self.lines:
                return self.lines[path]
            path = path[:-1]
        return None


class _Validator:
    def __init__(self, text: str, path: str | os.PathLike[str] | None) -> None:
        self.loc = KeyLocator(text)
        self.path = path

    def error(self, key_path: tuple, message: str) -> ConfigError:
        dotted = ".".join(str(p) if not isinstance(p, int) else f"[{p + 1}]" for p in key_path)
        dotted = dotted.replace(".[", "[")
        prefix = f"{dotted}: " if dotted else ""
        return ConfigError(prefix + message, path=self.path, line=self.loc.line(key_path))

    def table(self, value, key_path: tuple, allowed: tuple[str, ...] | None = None) -> dict:
        if not isinstance(value, dict):
            raise self.error(key_path, f"must be a table, got {_kind(value)}")
        if allowed is not None:
            for k in value:
                if k not in allowed:
                    raise self.error(key_path + (k,), f"unknown key {k!r} "
                                     f"(allowed: {', '.join(allowed)})")
        return value

    def number(self, value, key_path: tuple) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.error(key_path, f"must be a number, got {_kind(value)}")
        if not math.isfinite(value):
            raise self.error(key_path, f"must be finite, got {value}")
        return float(value)

    def string(self, value, key_path: tuple) -> str:
        if not isinstance(value, str):
            raise self.error(key_path, f"must be a string, got {_kind(value)}")
        return value

    def name(self, value, key_path: tuple, what: str) -> str:
        try:
            return check_name(value, what)
        except ConfigError as exc:
            raise self.error(key_path, exc.reason) from None

    def variable(self, name: str, value, key_path: tuple) -> Variable:
        self.name(name, key_path, "variable")
        var = self.table(value, key_path, VARIABLE_KEYS)
        if "range" not in var:
            raise self.error(key_path, "missing key 'range'")
        rng = var["range"]
        if not isinstance(rng, list) or len(rng) != 2:
            raise self.error(key_path + ("range",), f"must be [low, high], got {rng!r}")
        lo = self.number(rng[0], key_path + ("range",))
        hi = self.number(rng[1], key_path + ("range",))
        if not lo < hi:
            raise self.error(key_path + ("range",), f"needs low < high, got [{lo:g}, {hi:g}]")
        points = var.get("points", DEFAULT_UNIVERSE_POINTS)
        if isinstance(points, bool) or not isinstance(points, int) or not 2 <= points <= MAX_POINTS:
            raise self.error(key_path + ("points",),
                             f"must be an integer in 2..{MAX_POINTS}, got {points!r}")
        unit = self.string(var.get("unit", ""), key_path + ("unit",))
        if "sets" not in var:
            raise self.error(key_path, "missing key 'sets'")
        sets_path = key_path + ("sets",)
        sets_table = self.table(var["sets"], sets_path)
        if not sets_table:
            raise self.error(sets_path, "no sets defined")
        universe = np.linspace(lo, hi, points)
        sets = []
        for set_name, spec in sets_table.items():
            sp = sets_path + (set_name,)
            self.name(set_name, sp, "set")
            spec = self.table(spec, sp, SET_KEYS)
            for required in SET_KEYS:
                if required not in spec:
                    raise self.error(sp, f"missing key {required!r}")
            shape = self.string(spec["shape"], sp + ("shape",))
            if shape not in SHAPES:
                raise self.error(sp + ("shape",), f"unknown shape {shape!r} "
                                 f"(known: {', '.join(SHAPES)})")
            params = spec["params"]
            if not isinstance(params, list):
                raise self.error(sp + ("params",), f"must be a list of numbers, "
                                 f"got {_kind(params)}")
            values = [self.number(p, sp + ("params",)) for p in params]
            try:
                mf = make_membership(shape, values)
            except ConfigError as exc:
                raise self.error(sp + ("params",), exc.reason) from None
            if not np.any(mf.sample(universe) > 0.0):
                raise self.error(sp, f"set is zero everywhere on the range [{lo:g}, {hi:g}]")
            sets.append(FuzzySet(set_name, mf))
        return Variable(name, lo, hi, tuple(sets), points=points, unit=unit)

    def spec(self, data: dict) -> ControllerSpec:
        self.table(data, (), TOP_KEYS)
        name = self.string(data.get("name", ""), ("name",))
        description = self.string(data.get("description", ""), ("description",))
        defuzz = self.string(data.get("defuzzification", "centroid"), ("defuzzification",))
        if defuzz not in DEFUZZIFICATION_METHODS:
            raise self.error(("defuzzification",), f"must be one of "
                             f"{', '.join(DEFUZZIFICATION_METHODS)}, got {defuzz!r}")
        if "inputs" not in data:
            raise ConfigError("missing the input variables [inputs.NAME]", path=self.path)
        ins = self.table(data["inputs"], ("inputs",))
        if not ins:
            raise self.error(("inputs",), "no input variables")
        inputs = tuple(self.variable(n, v, ("inputs", n)) for n, v in ins.items())
        if "output" not in data:
            raise ConfigError("missing the output variable [output.NAME]", path=self.path)
        outs = self.table(data["output"], ("output",))
        if len(outs) != 1:
            where = ("output", list(outs)[1]) if len(outs) > 1 else ("output",)
            raise self.error(where, f"needs exactly one output variable, got {len(outs)}")
        (out_name, out_value), = outs.items()
        if out_name in ins:
            raise self.error(("output", out_name), f"{out_name!r} is also an input")
        output = self.variable(out_name, out_value, ("output", out_name))
        if "rules" not in data:
            raise ConfigError("missing the rules [[rules]]", path=self.path)
        rules_list = data["rules"]
        if not isinstance(rules_list, list) or not rules_list:
            raise self.error(("rules",), "must be a non-empty array of tables [[rules]]")
        by_name = {v.name: v for v in inputs}
        rules = []
        for i, item in enumerate(rules_list):
            rp = ("rules", i)
            item = self.table(item, rp, RULE_KEYS)
            for required in RULE_KEYS:
                if required not in item:
                    raise self.error(rp, f"missing key {required!r}")
            cond = self.string(item["if"], rp + ("if",))
            try:
                clauses, connective = parse_condition(cond)
                for clause in clauses:
                    check_clause(clause, by_name, out_name, where="")
            except ConfigError as exc:
                raise self.error(rp + ("if",), exc.reason) from None
            then = self.string(item["then"], rp + ("then",))
            parts = then.split()
            if len(parts) != 3 or parts[1].lower() != "is":
                raise self.error(rp + ("then",), f"must read '{out_name} is SET', got {then!r}")
            if parts[0] != out_name:
                raise self.error(rp + ("then",), f"the consequent must be about the output "
                                 f"{out_name!r}, got {parts[0]!r}")
            if parts[2] not in output.set_names():
                raise self.error(rp + ("then",), f"output {out_name!r} has no set {parts[2]!r} "
                                 f"(sets: {', '.join(output.set_names())})")
            rules.append(Rule(clauses, parts[2], connective))
        return ControllerSpec(inputs, output, tuple(rules), defuzzification=defuzz, name=name,
                              description=description)


def _kind(value) -> str:
    if isinstance(value, dict):
        return "a table"
    if isinstance(value, list):
        return "an array"
    if isinstance(value, bool):
        return f"the boolean {str(value).lower()}"
    if isinstance(value, str):
        return f"the string {value!r}"
    return f"{type(value).__name__} {value!r}"


def parse_spec(text: str, path: str | os.PathLike[str] | None = None) -> ControllerSpec:
    """Parse and validate the TOML ``text`` of a controller (``path`` names it in errors)."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        m = _TOML_ERR_LINE.search(str(exc))
        msg = re.sub(r"\s*\(at (line \d+, column \d+|end of document)\)", "", str(exc))
        raise ConfigError(f"invalid TOML: {msg}", path=path,
                          line=int(m.group(1)) if m else None) from None
    return _Validator(text, path).spec(data)


def load_spec(path: str | os.PathLike[str]) -> ControllerSpec:
    """Read and validate a controller file."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"not a UTF-8 text file ({exc.reason})", path=p) from None
    return parse_spec(text, p)


def load_controller(path: str | os.PathLike[str]) -> FuzzyController:
    """Build the controller described by a TOML file (see the module docstring).

    Raises
    ------
    ConfigError
        Invalid TOML or an invalid controller; the message names the file, line and problem.
    """
    return FuzzyController(load_spec(path))


def paper_controller_path() -> Path:
    """Path of the shipped ``paper_controller.toml`` (the paper preset, default ranges)."""
    return Path(str(resources.files("evslip") / "data" / "paper_controller.toml"))


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        r = repr(v)  # shortest round-trip form; always has '.', 'e' or is an integer literal
        return r if ("." in r or "e" in r) else r + ".0"
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def spec_to_toml(spec: ControllerSpec, *, header: str = "") -> str:
    """The TOML text of ``spec``; :func:`parse_spec` of it gives back an equal spec."""
    out: list[str] = []
    for line in header.splitlines():
        out.append(f"# {line}".rstrip())
    out.append(f"name = {_toml_value(spec.name)}")
    if spec.description:
        out.append(f"description = {_toml_value(spec.description)}")
    out.append(f"defuzzification = {_toml_value(spec.defuzzification)}")

    def variable(kind: str, var: Variable) -> None:
        out.append("")
        out.append(f"[{kind}.{var.name}]")
        out.append(f"range = {_toml_value([var.low, var.high])}")
        out.append(f"points = {var.points}")
        if var.unit:
            out.append(f"unit = {_toml_value(var.unit)}")
        out.append("")
        out.append(f"[{kind}.{var.name}.sets]")
        for fs in var.sets:
            out.append(f"{fs.name} = {{ shape = {_toml_value(fs.mf.shape)}, "
                       f"params = {_toml_value(list(fs.mf.params))} }}")

    for var in spec.inputs:
        variable("inputs", var)
    variable("output", spec.output)
    for rule in spec.rules:
        out.append("")
        out.append("[[rules]]")
        out.append(f"if = {_toml_value(rule.condition_text())}")
        out.append(f"then = {_toml_value(f'{spec.output.name} is {rule.consequent}')}")
    return "\n".join(out) + "\n"
