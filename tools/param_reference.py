"""Generate docs/reference/parameters.md from the parameter declarations in the source.

Reads every module under ``src/`` with Python's ``ast`` (no ROS, nothing imported)
and collects each ROS parameter declared through ``softarm_common.ros.params.declare``
(``declare(node, name, default, description, lo=, hi=, choices=, read_only=)``) or
through rclpy's ``declare_parameter``. A parameter belongs to the node whose
``*_node.py`` declares it; a helper module that declares parameters for several nodes
(``softarm_driver/valve_params.py``) gets one section per helper function, naming
the nodes that call it. Defaults, ranges and choices that name module constants are
resolved through the modules' own assignments and imports; what cannot be resolved
is printed as its expression.

    python tools/param_reference.py          # write docs/reference/parameters.md
    python tools/param_reference.py --check  # exit 1, saying what changed, if it is stale
"""

from __future__ import annotations

import argparse
import ast
import difflib
import operator
import re
import sys
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src"
OUTPUT = ROOT / "docs" / "reference" / "parameters.md"
#: The implementation of ``declare`` itself: its ``declare_parameter`` call is not a parameter.
IMPLEMENTATION = Path("softarm_common/softarm_common/ros/params.py")
#: Declares ``executor`` for every node; each node's default is its ``run_node`` call's.
RUNNER = Path("softarm_common/softarm_common/ros/run.py")

_BINOPS = {
    ast.Add: operator.add,
    ast.Sub: operator.sub,
    ast.Mult: operator.mul,
    ast.Div: operator.truediv,
    ast.FloorDiv: operator.floordiv,
    ast.Pow: operator.pow,
}
#: ``Parameter.Type.X`` defaults (declared without a value) and the type they give.
_PARAMETER_TYPES = {
    "BOOL": "bool",
    "INTEGER": "int",
    "DOUBLE": "float",
    "STRING": "string",
    "BOOL_ARRAY": "bool[]",
    "INTEGER_ARRAY": "int[]",
    "DOUBLE_ARRAY": "float[]",
    "STRING_ARRAY": "string[]",
    "BYTE_ARRAY": "byte[]",
}


class UnresolvedError(Exception):
    """An expression the resolver does not evaluate; its source text is shown instead."""


@dataclass(frozen=True)
class Unset:
    """A parameter declared with a type and no value (``Parameter.Type.X``)."""

    type_name: str


@dataclass
class Value:
    """An evaluated expression: its value, or None with the source text."""

    text: str
    value: Any = None
    resolved: bool = False
    via: str = ""  # the constant's name when the value came from one


@dataclass
class Param:
    """One declared parameter."""

    name: str
    default: Value
    description: str
    lo: Value | None = None
    hi: Value | None = None
    choices: Value | None = None
    read_only: bool | str = True
    line: int = 0


@dataclass
class Module:
    """A parsed source module."""

    name: str  # dotted, e.g. softarm_driver.valve_params
    path: Path
    tree: ast.Module
    constants: dict[str, ast.expr] = field(default_factory=dict)
    imports: dict[str, tuple[str, str]] = field(default_factory=dict)  # alias -> (module, name)
    #: Each class's attributes with a value (a dataclass's field defaults).
    classes: dict[str, dict[str, ast.expr]] = field(default_factory=dict)


class Source:
    """Every module under src/, parsed, with constant resolution across imports."""

    def __init__(self, src: Path) -> None:
        self.src = src
        self.modules: dict[str, Module] = {}
        for path in sorted(src.glob("*/*/**/*.py")):
            rel = path.relative_to(src)
            package_dir = rel.parts[0]
            if rel.parts[1] != package_dir or "test" in rel.parts[1:]:
                continue  # only the importable package, never its tests
            parts = list(rel.with_suffix("").parts[1:])
            if parts[-1] == "__init__":
                parts.pop()
            name = ".".join(parts)
            self.modules[name] = self._parse(name, path)

    @staticmethod
    def _parse(name: str, path: Path) -> Module:
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        module = Module(name, path, tree)
        is_package = path.name == "__init__.py"
        for node in tree.body:
            if isinstance(node, ast.Assign):
                for target in node.targets:
                    if isinstance(target, ast.Name):
                        module.constants[target.id] = node.value
            elif isinstance(node, ast.AnnAssign) and node.value is not None:
                if isinstance(node.target, ast.Name):
                    module.constants[node.target.id] = node.value
            elif isinstance(node, ast.ClassDef):
                module.classes[node.name] = {
                    item.target.id: item.value
                    for item in node.body
                    if isinstance(item, ast.AnnAssign)
                    and isinstance(item.target, ast.Name)
                    and item.value is not None
                }
            elif isinstance(node, ast.Import):
                for alias in node.names:
                    if alias.asname:
                        module.imports[alias.asname] = (alias.name, "")
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    anchor = name.split(".")
                    drop = node.level - 1 if is_package else node.level
                    anchor = anchor[: len(anchor) - drop] if drop else anchor
                    base = ".".join([*anchor, base] if base else anchor)
                for alias in node.names:
                    module.imports[alias.asname or alias.name] = (base, alias.name)
        return module

    def constant(self, module: Module, name: str, depth: int = 0) -> Any:
        """Return the value of ``name`` as ``module`` sees it, or raise Unresolved."""
        if depth > 10:
            raise UnresolvedError(name)
        if name in module.constants:
            return self.evaluate(module, module.constants[name], depth + 1)
        if name in module.imports:
            source, original = module.imports[name]
            if source in self.modules:
                return self.constant(self.modules[source], original, depth + 1)
        raise UnresolvedError(name)

    def class_attribute(self, module: Module, name: str, attr: str, depth: int = 0) -> Any:
        """Return ``name.attr`` for a class ``name`` as ``module`` sees it, or raise Unresolved."""
        if depth > 10:
            raise UnresolvedError(f"{name}.{attr}")
        if name in module.classes and attr in module.classes[name]:
            return self.evaluate(module, module.classes[name][attr], depth + 1)
        if name in module.imports:
            source, original = module.imports[name]
            if source in self.modules:
                return self.class_attribute(self.modules[source], original, attr, depth + 1)
        raise UnresolvedError(f"{name}.{attr}")

    def evaluate(self, module: Module, node: ast.expr, depth: int = 0) -> Any:
        """Evaluate a constant expression: literals, arithmetic, names of constants."""
        if isinstance(node, ast.Constant):
            return node.value
        if isinstance(node, (ast.Tuple, ast.List)):
            return [self.evaluate(module, item, depth) for item in node.elts]
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
            value = self.evaluate(module, node.operand, depth)
            return -value if isinstance(node.op, ast.USub) else +value
        if isinstance(node, ast.BinOp) and type(node.op) in _BINOPS:
            left = self.evaluate(module, node.left, depth)
            right = self.evaluate(module, node.right, depth)
            return _BINOPS[type(node.op)](left, right)
        if isinstance(node, ast.Name):
            return self.constant(module, node.id, depth)
        if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name):
            return self.class_attribute(module, node.value.id, node.attr, depth)
        if (
            isinstance(node, ast.Attribute)
            and isinstance(node.value, ast.Attribute)
            and node.value.attr == "Type"
            and node.attr in _PARAMETER_TYPES
        ):
            return Unset(_PARAMETER_TYPES[node.attr])
        raise UnresolvedError(ast.unparse(node))

    def value(self, module: Module, node: ast.expr) -> Value:
        """Evaluate ``node`` if possible, keeping its source text."""
        text = ast.unparse(node)
        try:
            result = self.evaluate(module, node)
        except (UnresolvedError, ArithmeticError, TypeError):
            return Value(text)
        via = text if isinstance(node, (ast.Name, ast.Attribute)) else ""
        return Value(text, result, True, via)


def _keywords(call: ast.Call) -> dict[str, ast.expr]:
    return {k.arg: k.value for k in call.keywords if k.arg}


def _string(node: ast.expr | None) -> str:
    if node is None:
        return ""
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        return node.value
    return ast.unparse(node)


def _is_declare(call: ast.Call) -> bool:
    func = call.func
    return (isinstance(func, ast.Name) and func.id == "declare") or (
        isinstance(func, ast.Attribute) and func.attr == "declare" and len(call.args) >= 4
    )


def _is_declare_parameter(call: ast.Call) -> bool:
    return isinstance(call.func, ast.Attribute) and call.func.attr == "declare_parameter"


def _descriptor(call: ast.Call | None) -> tuple[str, bool | str]:
    """Return description and read_only of an inline ``ParameterDescriptor(...)``."""
    if not isinstance(call, ast.Call):
        return ("", False)
    keywords = _keywords(call)
    read_only: bool | str = False
    if "read_only" in keywords:
        node = keywords["read_only"]
        read_only = node.value if isinstance(node, ast.Constant) else ast.unparse(node)
    return (_string(keywords.get("description")), read_only)


def declarations(source: Source, module: Module, body: ast.AST) -> Iterator[Param]:
    """Yield every parameter declared anywhere inside ``body``, in source order."""
    implementations = [
        n for n in ast.walk(body) if isinstance(n, ast.FunctionDef) and n.name == "declare"
    ]
    inside = {id(n) for f in implementations for n in ast.walk(f)}
    calls = [n for n in ast.walk(body) if isinstance(n, ast.Call) and id(n) not in inside]
    for call in sorted(calls, key=lambda c: (c.lineno, c.col_offset)):
        if _is_declare(call):
            args = list(call.args)
            keywords = _keywords(call)
            names = ["node", "name", "default", "description"]
            given = dict(zip(names, args, strict=False))
            given.update({k: v for k, v in keywords.items() if k in names})
            if "name" not in given or "default" not in given:
                continue
            read_only: bool | str = True
            if "read_only" in keywords:
                node = keywords["read_only"]
                read_only = node.value if isinstance(node, ast.Constant) else ast.unparse(node)
            yield Param(
                name=_string(given["name"]),
                default=source.value(module, given["default"]),
                description=_string(given.get("description")),
                lo=source.value(module, keywords["lo"]) if "lo" in keywords else None,
                hi=source.value(module, keywords["hi"]) if "hi" in keywords else None,
                choices=(
                    source.value(module, keywords["choices"]) if "choices" in keywords else None
                ),
                read_only=read_only,
                line=call.lineno,
            )
        elif _is_declare_parameter(call) and call.args:
            keywords = _keywords(call)
            args = list(call.args)
            default = args[1] if len(args) > 1 else keywords.get("value")
            descriptor = args[2] if len(args) > 2 else keywords.get("descriptor")
            description, read_only = _descriptor(descriptor)
            yield Param(
                name=_string(args[0]),
                default=source.value(module, default) if default else Value("", None, True),
                description=description,
                read_only=read_only,
                line=call.lineno,
            )


@dataclass
class Section:
    """One table of the reference: a node, or a helper function's shared parameters."""

    title: str
    intro: list[str]
    params: list[Param]


def _entry_points(src: Path) -> dict[str, tuple[str, str]]:
    """Map module name -> (package, executable): console scripts and plain ``scripts/``."""
    found: dict[str, tuple[str, str]] = {}
    for setup in sorted(src.glob("*/setup.py")):
        text = setup.read_text(encoding="utf-8")
        for executable, module in re.findall(r"[\"'](\w+)\s*=\s*([\w.]+):main[\"']", text):
            found[module] = (setup.parent.name, executable)
    for script in sorted(src.glob("*/scripts/*")):
        text = script.read_text(encoding="utf-8")
        for module in re.findall(r"^from ([\w.]+) import main$", text, re.MULTILINE):
            found[module] = (script.parent.parent.name, script.name)
    return found


def _node_name(tree: ast.Module) -> str | None:
    """The name a node passes to ``super().__init__("name")``."""
    for call in ast.walk(tree):
        if (
            isinstance(call, ast.Call)
            and isinstance(call.func, ast.Attribute)
            and call.func.attr == "__init__"
            and isinstance(call.func.value, ast.Call)
            and isinstance(call.func.value.func, ast.Name)
            and call.func.value.func.id == "super"
            and call.args
            and isinstance(call.args[0], ast.Constant)
        ):
            return str(call.args[0].value)
    return None


def _executor(tree: ast.Module) -> str:
    """The executor a node module's ``run_node`` call chooses (``single`` unless it says)."""
    for call in ast.walk(tree):
        is_run = isinstance(call, ast.Call) and isinstance(call.func, ast.Name)
        if is_run and call.func.id == "run_node":
            for keyword in call.keywords:
                if keyword.arg == "executor" and isinstance(keyword.value, ast.Constant):
                    return str(keyword.value.value)
    return "single"


def _calls(module: Module, helper_module: str, function: str) -> bool:
    """Whether ``module`` calls ``helper_module.function`` (imported by name or via its module)."""
    for node in ast.walk(module.tree):
        if not isinstance(node, ast.Call):
            continue
        func = node.func
        if isinstance(func, ast.Name) and func.id == function:
            if module.imports.get(function) == (helper_module, function):
                return True
        elif (
            isinstance(func, ast.Attribute)
            and func.attr == function
            and isinstance(func.value, ast.Name)
        ):
            source, name = module.imports.get(func.value.id, ("", ""))
            if (f"{source}.{name}" if name else source) == helper_module:
                return True
    return False


def collect(src: Path = SRC) -> list[Section]:
    """Every section of the reference: nodes first, then shared helpers."""
    source = Source(src)
    entries = _entry_points(src)
    node_modules = [m for m in source.modules.values() if m.path.name.endswith("_node.py")]
    helpers: dict[tuple[str, str], list[Param]] = {}
    elsewhere: list[Section] = []
    for module in source.modules.values():
        if module.path.relative_to(src) in (IMPLEMENTATION, RUNNER) or module in node_modules:
            continue
        lines: set[int] = set()
        for function in module.tree.body:
            if isinstance(function, ast.FunctionDef):
                params = list(declarations(source, module, function))
                if params:
                    helpers[(module.name, function.name)] = params
                    lines |= {p.line for p in params}
        rest = [p for p in declarations(source, module, module.tree) if p.line not in lines]
        if rest:
            # Declared outside a helper function (in a class?): listed, but not attributed.
            rel = module.path.relative_to(src.parent).as_posix()
            print(f"note: {rel} declares parameters outside a *_node.py", file=sys.stderr)
            elsewhere.append(Section(f"`{rel}`", ["Declared outside a node module."], rest))

    def label(module: Module) -> str:
        return entries.get(module.name, ("", module.path.stem))[1]

    sections: list[Section] = []
    users: dict[tuple[str, str], list[str]] = {key: [] for key in helpers}
    for module in sorted(node_modules, key=label):
        package, executable = entries.get(module.name, (module.path.parts[-3], label(module)))
        rel = module.path.relative_to(src.parent).as_posix()
        node_name = _node_name(module.tree) or executable
        intro = [
            f"`ros2 run {package} {executable}`; node name `{node_name}`; `{rel}`; "
            f"`executor` `{_executor(module.tree)}`."
        ]
        shared = []
        for key in helpers:
            helper_module, function = key
            if _calls(module, helper_module, function):
                users[key].append(executable)
                shared.append(f"`{_short(helper_module, function)}`")
        if shared:
            intro.append(
                "Also declares the shared parameters of "
                + " and ".join(shared)
                + " (tables below)."
            )
        params = list(declarations(source, module, module.tree))
        sections.append(Section(f"`{executable}`", intro, params))
    for key, params in helpers.items():
        helper_module, function = key
        module = source.modules[helper_module]
        rel = module.path.relative_to(src.parent).as_posix()
        nodes = ", ".join(f"`{n}`" for n in sorted(users[key])) or "no node"
        intro = [
            f"Declared by `{function}` in `{rel}` for {nodes}, with the same names, "
            "defaults and ranges in each."
        ]
        title = f"`{_short(helper_module, function)}` ({', '.join(sorted(users[key]))})"
        sections.append(Section(title, intro, params))
    return sections + elsewhere


def _short(module: str, function: str) -> str:
    """Name a helper by its module's last part: ``valve_params.declare_register_map``."""
    return f"{module.rsplit('.', 1)[-1]}.{function}"


def _literal(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, list):
        return "[" + ", ".join(_literal(v) for v in value) + "]"
    return repr(value)


def _type_of(value: Value) -> str:
    if not value.resolved:
        return "?"
    v = value.value
    if isinstance(v, Unset):
        return v.type_name
    if isinstance(v, bool):
        return "bool"
    if isinstance(v, int):
        return "int"
    if isinstance(v, float):
        return "float"
    if isinstance(v, str):
        return "string"
    if isinstance(v, list):
        kinds = {_type_of(Value("", item, True)) for item in v}
        return (kinds.pop() if len(kinds) == 1 else "?") + "[]"
    return "?"


def _default(value: Value) -> str:
    if not value.resolved:
        return f"`{value.text}`"
    if isinstance(value.value, Unset):
        return "(unset)"
    text = f"`{_literal(value.value)}`"
    return f"{text} (`{value.via}`)" if value.via else text


def _number(value: Value) -> str:
    return repr(value.value) if value.resolved else f"`{value.text}`"


def _allowed(param: Param) -> str:
    parts = []
    if param.lo is not None or param.hi is not None:
        lo = _number(param.lo) if param.lo else "?"
        hi = _number(param.hi) if param.hi else "?"
        parts.append(f"{lo} to {hi}")
    if param.choices is not None:
        if param.choices.resolved and isinstance(param.choices.value, list):
            parts.append(", ".join(f"`{c}`" for c in param.choices.value))
        else:
            parts.append(f"`{param.choices.text}`")
    return "; ".join(parts)


def _cell(text: str) -> str:
    return " ".join(text.split()).replace("|", "\\|")


def render(sections: list[Section]) -> str:
    """The markdown reference."""
    lines = [
        "# Parameter reference",
        "",
        "<!-- Generated by tools/param_reference.py from the source: do not edit."
        " Run `make reference`. -->",
        "",
        "Every ROS parameter a softarm node declares, as the source declares it (through",
        "`softarm_common.ros.params.declare`, which also gives `ros2 param describe` the",
        "description and range). Set one with `-p name:=value` after `--ros-args`, or under",
        "`parameters:` of a node in a bringup configuration. A value outside its range or",
        "choices stops the node at start with one line naming the parameter (exit code 2).",
        "Read-only parameters are fixed at start. Defaults are shown as YAML values; a default",
        "taken from a named constant names it.",
        "",
        "Every node also takes rclpy's own `use_sim_time` (default `false`), and "
        "`executor` (`events`, `single` or `multi`, read-only): which rclpy executor "
        "runs its callbacks. Each node's default, chosen from measurements, is named "
        "under its heading; see docs/results/benchmarks.md.",
        "",
    ]
    for section in sections:
        lines += [f"## {section.title}", "", *section.intro, ""]
        if not section.params:
            lines += ["No parameters of its own.", ""]
            continue
        lines += [
            "| parameter | type | default | range or choices | read-only | description |",
            "|---|---|---|---|---|---|",
        ]
        for p in section.params:
            read_only = (
                ("yes" if p.read_only else "no")
                if isinstance(p.read_only, bool)
                else f"`{p.read_only}`"
            )
            row = [
                f"`{p.name}`",
                _type_of(p.default),
                _default(p.default),
                _allowed(p),
                read_only,
                p.description,
            ]
            lines.append("| " + " | ".join(_cell(c) for c in row) + " |")
        lines.append("")
    return "\n".join(lines).rstrip() + "\n"


_ROW = re.compile(r"^\| `([^`]+)` \|")


def _rows(text: str) -> dict[str, dict[str, str]]:
    """Section title -> parameter name -> table row, read back from a reference."""
    rows: dict[str, dict[str, str]] = {}
    section = ""
    for line in text.splitlines():
        if line.startswith("## "):
            section = line[3:].strip()
            rows[section] = {}
        elif section and (match := _ROW.match(line)):
            rows[section][match.group(1)] = line
    return rows


def changes(old: str, new: str) -> list[str]:
    """Say what differs between two references, parameter by parameter where possible."""
    before, after = _rows(old), _rows(new)
    said = []
    for section in sorted(before.keys() - after.keys()):
        said.append(f"section {section} removed")
    for section in sorted(after.keys() - before.keys()):
        said.append(f"section {section} added")
    for section in sorted(before.keys() & after.keys()):
        old_rows, new_rows = before[section], after[section]
        for name in sorted(old_rows.keys() - new_rows.keys()):
            said.append(f"{section}: parameter `{name}` removed")
        for name in sorted(new_rows.keys() - old_rows.keys()):
            said.append(f"{section}: parameter `{name}` added")
        for name in sorted(old_rows.keys() & new_rows.keys()):
            if old_rows[name] != new_rows[name]:
                said.append(f"{section}: parameter `{name}` changed")
    if not said:
        diff = difflib.unified_diff(
            old.splitlines(), new.splitlines(), "on disk", "from source", lineterm="", n=0
        )
        said = [line for line in diff if not line.startswith(("---", "+++", "@@"))][:20]
    return said


def main(argv: list[str] | None = None) -> int:
    """Write the reference, or with ``--check`` say whether the one on disk is current."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="exit 1 if the file is stale")
    parser.add_argument("--output", type=Path, default=OUTPUT, help="the markdown file")
    args = parser.parse_args(argv)
    text = render(collect())
    shown = args.output.relative_to(ROOT) if args.output.is_relative_to(ROOT) else args.output
    if args.check:
        if not args.output.exists():
            print(f"{shown} is missing: run 'make reference'", file=sys.stderr)
            return 1
        current = args.output.read_text(encoding="utf-8")
        if current != text:
            print(f"{shown} is stale (run 'make reference'):", file=sys.stderr)
            for line in changes(current, text):
                print(f"  {line}", file=sys.stderr)
            return 1
        print(f"{shown} is current")
        return 0
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(text, encoding="utf-8")
    print(f"wrote {shown}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
