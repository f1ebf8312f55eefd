"""The dashboard's ES modules joined into one script, built in memory by the service: no build step, no file.

A first visit otherwise asks for some twenty modules, and on a busy 2-core machine Chromium spends a quarter
of a second fetching and instantiating them before the page's first line runs. One script is one request.

Each module becomes a factory that runs on its first use, as the browser runs a module once, on its first
import, after the modules it imports: its import statements become ``const {a, b: c} = load("api.js");`` in
place, ``import("./x.js")`` becomes a promise of ``load("x.js")``, and its exports are returned at its end.
That is the module semantics for the forms the dashboard uses, and only those are accepted: named and default
imports, all at the top of a module; ``export`` before a function, class or const declaration; ``export {x
as default}``; dynamic imports of a string literal. Any other import or export form at the start of a line,
an import cycle (a factory would see its partner half built), a specifier that names no file: each is a
:class:`BundleError` naming the file and line.

Every module keeps its line numbers (a replaced statement keeps its line count), and the bundle's source map
(an index map, one section per module) maps each line back to its file, so devtools and stack traces show the
dashboard's own files.
"""

from __future__ import annotations

import itertools
import json
import posixpath
import re
from dataclasses import dataclass
from pathlib import Path

LOAD = "__rewardlab_load"
"""The loader's name inside a factory: a name no module of the dashboard uses."""

_NAMED_IMPORT = re.compile(r'^import\s*\{([^}]*)\}\s*from\s*"([^"]+)"\s*;?', re.M)
_DEFAULT_IMPORT = re.compile(r'^import\s+([A-Za-z_$][\w$]*)\s+from\s*"([^"]+)"\s*;?', re.M)
_EXPORT_DECLARATION = re.compile(
    r"^export\s+((?:async\s+)?function\s*\*?\s*|class\s+|const\s+)([A-Za-z_$][\w$]*)", re.M
)
_EXPORT_LIST = re.compile(r"^export\s*\{([^}]*)\}\s*;?", re.M)
_DYNAMIC_IMPORT = re.compile(r'\bimport\(\s*"([^"]+)"\s*\)')
_ANY_DYNAMIC_IMPORT = re.compile(r"\bimport\s*\(")
_IMPORT_OR_EXPORT_LINE = re.compile(r"^(import(?!\s*\()|export)\b", re.M)
_IDENTIFIER = re.compile(r"[A-Za-z_$][\w$]*$")


_REGEX_AFTER_WORDS = frozenset(
    (
        "return",
        "typeof",
        "instanceof",
        "in",
        "of",
        "new",
        "delete",
        "void",
        "throw",
        "case",
        "do",
        "else",
    )
)
_REGEX_AFTER_CHARS = frozenset("(,=:[!&|?{};+-*%<>~^")


def blank_non_code(text: str) -> str:
    """``text`` with every comment, string, template literal and regular expression literal turned to spaces
    (newlines kept): the same length and lines, so a match in it is a match in ``text`` at the same place, and
    a brace in it is a brace of the code.

    A ``/`` starts a regular expression where an operand is expected (at the start, after an operator, a
    punctuator other than ``)`` and ``]``, or a keyword such as ``return``), as a JavaScript tokenizer decides.
    """
    blanker = _Blanker(text)
    blanker.scan(0, until_brace=False)
    return "".join(blanker.out)


class _Blanker:
    def __init__(self, text: str) -> None:
        self.text = text
        self.n = len(text)
        self.out = list(text)

    def blank(self, start: int, end: int) -> int:
        for k in range(start, min(end, self.n)):
            if self.out[k] != "\n":
                self.out[k] = " "
        return end

    def quoted_end(self, i: int) -> int:
        """``i`` at an opening quote: the index after its closing one."""
        text, quote, j = self.text, self.text[i], i + 1
        while j < self.n and text[j] != quote and text[j] != "\n":
            j += 2 if text[j] == "\\" else 1
        return j + 1

    def template_end(self, i: int) -> int:
        """``i`` at a backquote: the index after the closing one (``${...}`` scanned as code)."""
        text, j = self.text, i + 1
        while j < self.n:
            if text[j] == "\\":
                j += 2
            elif text[j] == "`":
                return j + 1
            elif text.startswith("${", j):
                j = self.scan(j + 2, until_brace=True) + 1
            else:
                j += 1
        return self.n

    def regex_end(self, i: int) -> int:
        """``i`` at a regular expression's opening slash: the index after its flags."""
        text, j, in_class = self.text, i + 1, False
        while j < self.n and text[j] != "\n":
            c = text[j]
            if c == "\\":
                j += 1
            elif c == "[":
                in_class = True
            elif c == "]":
                in_class = False
            elif c == "/" and not in_class:
                j += 1
                while j < self.n and (text[j].isalnum() or text[j] == "_"):
                    j += 1
                return j
            j += 1
        return j

    def literal_end(self, i: int, previous: str) -> int | None:
        """Where the comment or literal starting at ``i`` ends; None where ``i`` starts neither."""
        text, c = self.text, self.text[i]
        if text.startswith("//", i):
            end = text.find("\n", i)
            return self.n if end < 0 else end
        if text.startswith("/*", i):
            end = text.find("*/", i + 2)
            return self.n if end < 0 else end + 2
        if c in "'\"":
            return self.quoted_end(i)
        if c == "`":
            return self.template_end(i)
        if c == "/" and (
            previous == "" or previous in _REGEX_AFTER_CHARS or previous in _REGEX_AFTER_WORDS
        ):
            return self.regex_end(i)
        return None

    def scan(self, i: int, until_brace: bool) -> int:
        """Blank from ``i`` on; with ``until_brace``, stop at the ``}`` that closes a template's ``${``."""
        text, depth = self.text, 0
        previous = ""  # the last code character that is not whitespace, or the word it ends
        while i < self.n:
            end = self.literal_end(i, previous)
            if end is not None:
                if not text.startswith(("//", "/*"), i):
                    previous = "a"  # a literal is an operand
                i = self.blank(i, end)
                continue
            c = text[i]
            if c.isalnum() or c in "_$":
                start = i
                while i < self.n and (text[i].isalnum() or text[i] in "_$"):
                    i += 1
                previous = text[start:i]
                continue
            if c == "{":
                depth += 1
            elif c == "}":
                if until_brace and depth == 0:
                    return i
                depth -= 1
            if not c.isspace():
                previous = c
            i += 1
        return self.n


class BundleError(ValueError):
    """A module the bundler cannot join (the message names its file and line)."""


@dataclass(frozen=True)
class Module:
    name: str
    """Its path under the dashboard's folder, in POSIX form ("pages/run.js")."""
    body: str
    """Its text with imports and exports rewritten, the same number of lines as the file."""
    exports: dict[str, str]
    """Exported name -> the local name it exports."""
    imports: tuple[str, ...]
    """The modules it imports statically, in order."""
    dynamic_imports: tuple[str, ...]


@dataclass(frozen=True)
class Bundle:
    script: str
    source_map: str
    modules: tuple[str, ...]
    """Every module in it, in the order their factories are defined."""


def _line_of(text: str, offset: int) -> int:
    return text.count("\n", 0, offset) + 1


def _resolve(importer: str, specifier: str, where: str) -> str:
    if not specifier.startswith(("./", "../")):
        raise BundleError(f"{where}: only relative imports are bundled, not {specifier!r}")
    resolved = posixpath.normpath(posixpath.join(posixpath.dirname(importer), specifier))
    if resolved.startswith("../"):
        raise BundleError(f"{where}: {specifier!r} is outside the dashboard's folder")
    return resolved


def _bindings(names: str, where: str) -> list[tuple[str, str]]:
    """``a, b as c`` -> [("a", "a"), ("b", "c")]: (the name on the exporting side, the name on this side)."""
    pairs = []
    for item in names.split(","):
        item = item.strip()
        if not item:
            continue
        parts = item.split()
        if len(parts) == 1 and _IDENTIFIER.match(parts[0]):
            pairs.append((parts[0], parts[0]))
        elif len(parts) == 3 and parts[1] == "as" and all(_IDENTIFIER.match(p) for p in parts[::2]):
            pairs.append((parts[0], parts[2]))
        else:
            raise BundleError(f"{where}: cannot bundle the binding {item!r}")
    return pairs


def _same_lines(replacement: str, original: str) -> str:
    """``replacement`` followed by as many newlines as ``original`` spans, so later lines keep their numbers."""
    return replacement + "\n" * original.count("\n")


@dataclass
class _Source:
    """A module's text, what of it is code, and the statements rewritten in it so far."""

    name: str
    text: str
    code: str
    statements: list[tuple[int, int, str]]
    """(start, end, replacement), for the text between start and end."""

    def top_level(self, position: int) -> bool:
        """Code (not in a comment or a literal) outside every brace: where a module's statements are."""
        code = self.code
        return code[position] == self.text[position] and code.count("{", 0, position) == code.count(
            "}", 0, position
        )

    def where(self, position: int) -> str:
        return f"{self.name}:{_line_of(self.text, position)}"

    def rewritten(self) -> str:
        parts, position = [], 0
        for start, end, replacement in sorted(self.statements):
            parts += [self.text[position:start], replacement]
            position = end
        parts.append(self.text[position:])
        return "".join(parts)


def _rewrite_imports(source: _Source) -> list[tuple[int, int, str]]:
    """The module's static imports as loads, in place; returns (start, end, module imported) of each."""
    imports = []
    for match in _NAMED_IMPORT.finditer(source.text):
        if source.top_level(match.start()):
            where = source.where(match.start())
            target = _resolve(source.name, match.group(2), where)
            pattern = ", ".join(
                theirs if theirs == ours else f"{theirs}: {ours}"
                for theirs, ours in _bindings(match.group(1), where)
            )
            replacement = f'const {{ {pattern} }} = {LOAD}("{target}");'
            source.statements.append(
                (match.start(), match.end(), _same_lines(replacement, match.group(0)))
            )
            imports.append((match.start(), match.end(), target))
    for match in _DEFAULT_IMPORT.finditer(source.text):
        if source.top_level(match.start()):
            target = _resolve(source.name, match.group(2), source.where(match.start()))
            replacement = f'const {match.group(1)} = {LOAD}("{target}").default;'
            source.statements.append((match.start(), match.end(), replacement))
            imports.append((match.start(), match.end(), target))
    imports.sort()
    # A module's imports all run before its body. They stay in place, so only comments may come before or
    # between them.
    if imports and source.code[: imports[0][0]].strip(" \t\n;"):
        before = source.code[: imports[0][0]]
        offset = len(before) - len(before.lstrip(" \t\n;"))
        raise BundleError(
            f"{source.where(offset)}: code before an import statement; imports go first"
        )
    for (_, end, _), (next_start, _, _) in itertools.pairwise(imports):
        between = source.code[end:next_start]
        if between.strip():
            offset = end + len(between) - len(between.lstrip())
            raise BundleError(
                f"{source.where(offset)}: code between import statements; imports go first"
            )
    return imports


def _rewrite_exports(source: _Source) -> dict[str, str]:
    """The module's exports removed from its text; returns exported name -> local name."""
    exports: dict[str, str] = {}
    for match in _EXPORT_DECLARATION.finditer(source.text):
        if source.top_level(match.start()):
            exports[match.group(2)] = match.group(2)
            source.statements.append((match.start(), match.start() + len("export"), ""))
    for match in _EXPORT_LIST.finditer(source.text):
        if source.top_level(match.start()):
            for local, exported in _bindings(match.group(1), source.where(match.start())):
                exports[exported] = local
            source.statements.append((match.start(), match.end(), _same_lines("", match.group(0))))
    return exports


def _rewrite_dynamic_imports(source: _Source) -> list[str]:
    """Each ``import("./x.js")`` as a promise of its load; returns the modules so imported."""
    imported = []
    for match in _ANY_DYNAMIC_IMPORT.finditer(source.code):
        literal = _DYNAMIC_IMPORT.match(source.text, match.start())
        if literal is None:
            raise BundleError(
                f"{source.where(match.start())}: a dynamic import must name its module as a string "
                "literal"
            )
        target = _resolve(source.name, literal.group(1), source.where(match.start()))
        imported.append(target)
        replacement = f'Promise.resolve().then(() => {LOAD}("{target}"))'
        source.statements.append((match.start(), literal.end(), replacement))
    return imported


def parse_module(name: str, text: str) -> Module:
    """Rewrite one module's imports and exports (see the module docstring); :class:`BundleError` if it uses
    another form."""
    source = _Source(name, text, blank_non_code(text), [])
    imports = _rewrite_imports(source)
    exports = _rewrite_exports(source)
    # Every statement of the module's top level that starts with import or export is one of the above.
    covered = [(start, end) for start, end, _ in source.statements]
    for match in _IMPORT_OR_EXPORT_LINE.finditer(source.code):
        if source.top_level(match.start()) and not any(a <= match.start() < b for a, b in covered):
            line = text[match.start() : text.find("\n", match.start())]
            raise BundleError(
                f"{source.where(match.start())}: cannot bundle {line.strip()!r} (the forms bundled: "
                "named and default imports, export before a function, class or const declaration, "
                "export { x as y })"
            )
    dynamic = _rewrite_dynamic_imports(source)
    return Module(
        name, source.rewritten(), exports, tuple(t for _, _, t in imports), tuple(dynamic)
    )


def _module_order(modules: dict[str, Module], entry: str) -> list[str]:
    """Depth first from ``entry`` (dependencies before dependants); a cycle of static imports is an error."""
    order: list[str] = []
    state: dict[str, str] = {}

    def visit(name: str, path: list[str]) -> None:
        if state.get(name) == "done":
            return
        if state.get(name) == "visiting":
            cycle = " -> ".join([*path[path.index(name) :], name])
            raise BundleError(f"an import cycle: {cycle}")
        state[name] = "visiting"
        module = modules[name]
        for target in module.imports:
            visit(target, [*path, name])
        state[name] = "done"
        order.append(name)
        for target in module.dynamic_imports:
            visit(target, [])

    visit(entry, [])
    return order


def read_modules(directory: Path, entry: str) -> dict[str, Module]:
    """Every module reachable from ``entry``, statically or dynamically, parsed."""
    modules: dict[str, Module] = {}
    pending = [entry]
    while pending:
        name = pending.pop()
        if name in modules:
            continue
        path = directory / name
        if not path.is_file():
            raise BundleError(f"{name}: no such module under {directory}")
        modules[name] = parse_module(name, path.read_text(encoding="utf-8"))
        pending += [*modules[name].imports, *modules[name].dynamic_imports]
    return modules


_PRELUDE = f"""// The dashboard's modules in one script, built by the service (app/dashboard_bundle.py) from the files beside
// this URL. Each runs on first use, after what it imports, as a module would; lines keep their numbers.
(() => {{
  "use strict";
  const factories = new Map();
  const exported = new Map();
  function {LOAD}(name) {{
    if (!exported.has(name)) {{
      exported.set(name, null); // no cycles: the bundler refuses them
      exported.set(name, factories.get(name)({LOAD}));
    }}
    return exported.get(name);
  }}
"""


def _identity_mappings(lines: int) -> str:
    """Source map mappings of ``lines`` generated lines, line i to line i of the source, column 0."""
    return ";".join(["AAAA"] + ["AACA"] * (lines - 1)) if lines else ""


def build_bundle(directory: Path, entry: str = "app.js") -> Bundle:
    """The bundle of ``entry`` and every module it reaches under ``directory`` (:class:`BundleError` if one
    cannot be bundled)."""
    modules = read_modules(directory, entry)
    order = _module_order(modules, entry)
    chunks = [_PRELUDE]
    line = _PRELUDE.count("\n")  # lines so far: the next chunk starts on line `line` (0-based)
    sections = []
    for name in order:
        module = modules[name]
        header = f"  factories.set({json.dumps(name)}, function ({LOAD}) {{ 'use strict';\n"
        body = module.body if module.body.endswith("\n") else module.body + "\n"
        exports = ", ".join(
            local if local == exported else f"{json.dumps(exported)}: {local}"
            for exported, local in module.exports.items()
        )
        footer = f"  return {{ {exports} }};\n  }});\n"
        chunks += [header, body, footer]
        line += header.count("\n")
        body_lines = body.count("\n")
        sections.append(
            {
                "offset": {"line": line, "column": 0},
                "map": {
                    "version": 3,
                    "sources": [name],
                    "names": [],
                    "mappings": _identity_mappings(body_lines),
                },
            }
        )
        line += body_lines + footer.count("\n")
    chunks.append(f'  {LOAD}("{entry}");\n}})();\n')
    source_map = json.dumps({"version": 3, "sections": sections})
    return Bundle("".join(chunks), source_map, tuple(order))
