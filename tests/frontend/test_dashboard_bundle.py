"""The dashboard's bundle (app/dashboard_bundle.py) against V8's own module system, run by node: the same
imports and exports for every module of the dashboard, the same behaviour for a program of modules, refused
forms named by file and line, and every line where its source map says."""

from __future__ import annotations

import json
import posixpath
import subprocess
from pathlib import Path

import pytest

from app.dashboard_bundle import BundleError, blank_non_code, build_bundle, read_modules
from app.main import find_frontend_dir
from tests.frontend.node_module import NODE

MODULE_GRAPH = Path(__file__).with_name("module_graph.mjs")


def node(*args: str, stdin: str = "") -> str:
    done = subprocess.run(
        [NODE, *args], input=stdin, capture_output=True, text=True, timeout=60, check=False
    )
    assert done.returncode == 0, done.stderr
    return done.stdout


def test_every_dashboard_module_imports_and_exports_what_v8_says() -> None:
    directory = find_frontend_dir()
    modules = read_modules(directory, "app.js")
    assert len(modules) >= 20 and "vendor/uplot/uPlot.esm.js" in modules
    v8 = json.loads(
        node(
            "--no-warnings",
            "--experimental-vm-modules",
            str(MODULE_GRAPH),
            str(directory),
            stdin=json.dumps(sorted(modules)),
        )
    )
    for name, module in modules.items():
        specifiers = v8[name]["imports"]
        resolved = [
            posixpath.normpath(posixpath.join(posixpath.dirname(name), s)) for s in specifiers
        ]
        assert sorted(set(module.imports)) == sorted(set(resolved)), name
        assert sorted(module.exports) == v8[name]["exports"], name
    # uPlot's one commented-out export is no export
    assert list(modules["vendor/uplot/uPlot.esm.js"].exports) == ["default"]


PROGRAM = {
    "lib/b.js": """\
log.push("b evaluated");
export const x = 1;
export function y() {
  return "y";
}
export class K {
  static tag = "K";
}
export async function later() {
  return 42;
}
""",
    "c.js": """\
// import { nothing } from "./nowhere.js";
/* export const hidden = 1;
export function hiddenToo() {} */
log.push("c evaluated");
const thing = { name: "the default" };
const text = `import { a } from "./x.js"; ${"export"} ${{ a: "{" }.a}`;
const pattern = /import\\("\\.\\/fake\\.js"\\)|[/"'`]/g;
const ratio = 6 / 3 / 2;
export { thing as default, text, pattern, ratio };
""",
    "lazy.js": """\
import { x } from "./lib/b.js";
log.push("lazy evaluated");
export const value = x + 1;
""",
    "main.js": """\
import {
  x,
  y as why,
  K,
  later,
} from "./lib/b.js";
// between imports: a comment only
import thing from "./c.js";
import { text, pattern, ratio } from "./c.js";
log.push("main evaluated");
log.push(`x=${x} y=${why()} K=${K.tag} default=${thing.name} ratio=${ratio}`);
log.push(`text=${text} pattern=${pattern.source} this=${typeof this}`);
later().then((value) => log.push(`later=${value}`));
log.push(typeof x === "number" && typeof lazyValue === "undefined" ? "lazy not yet run" : "lazy ran early");
import("./lazy.js").then((lazy) => {
  log.push(`lazy value=${lazy.value}`);
  return import("./lazy.js");
}).then((again) => {
  log.push(`again ${again.value}`);
  done();
});
log.push("main done");
""",
}


def write_program(folder: Path, files: dict[str, str]) -> None:
    for name, text in files.items():
        path = folder / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)


HARNESS = "globalThis.log = []; globalThis.done = () => console.log(JSON.stringify(log));\n"


def test_a_program_of_modules_behaves_bundled_as_node_runs_it(tmp_path: Path) -> None:
    write_program(tmp_path, PROGRAM)
    entry = (tmp_path / "main.js").as_uri()
    native = node("--input-type=module", "-e", f"{HARNESS}await import({json.dumps(entry)});")
    bundle = build_bundle(tmp_path, entry="main.js")
    script = tmp_path / "bundle.cjs"
    script.write_text(HARNESS + bundle.script)
    bundled = node(str(script))
    log = json.loads(native)
    assert json.loads(bundled) == log
    # What the program shows, so the equality above is about something
    assert log[:3] == ["b evaluated", "c evaluated", "main evaluated"]
    assert "x=1 y=y K=K default=the default ratio=1" in log
    assert 'text=import { a } from "./x.js"; export { pattern=' in log[4]
    assert log[4].endswith("this=undefined")
    assert log.index("lazy evaluated") > log.index("main done")
    assert log[-2:] == ["lazy value=2", "again 2"] and log.count("lazy evaluated") == 1
    assert set(bundle.modules) == set(PROGRAM)


def test_each_bundled_line_is_where_the_source_map_says(tmp_path: Path) -> None:
    bundle = build_bundle(find_frontend_dir())
    lines = bundle.script.split("\n")
    sections = json.loads(bundle.source_map)["sections"]
    assert [s["map"]["sources"][0] for s in sections] == list(bundle.modules)
    unchanged = 0
    for section in sections:
        name = section["map"]["sources"][0]
        text_of_file = (find_frontend_dir() / name).read_text()
        source = text_of_file.split("\n")
        code = blank_non_code(text_of_file).split(
            "\n"
        )  # what is code: an export in a comment stays
        start = section["offset"]["line"]
        mapped = section["map"]["mappings"].split(";")
        assert len(mapped) == len(source) - (source[-1] == "")  # one mapping per line of the file
        in_import = False
        for number, text in enumerate(source[: len(mapped)]):
            bundled = lines[start + number]
            if text.startswith("import ") or in_import:  # rewritten in place, over the same lines
                in_import = ' from "' not in text
            elif code[number].startswith("export {"):
                assert bundled == "", (name, number + 1)
            elif code[number].startswith("export "):
                assert bundled == text.removeprefix("export"), (name, number + 1)
            elif "import(" not in text:
                assert bundled == text, (name, number + 1)
                unchanged += 1
    assert unchanged > 4000


@pytest.mark.parametrize(
    ("files", "message"),
    [
        ({"main.js": 'import * as all from "./b.js";\n', "b.js": ""}, "main.js:1: cannot bundle"),
        (
            {"main.js": "const a = 1;\nexport let b = 2;\n"},
            "main.js:2: cannot bundle 'export let b = 2;'",
        ),
        ({"main.js": 'export * from "./b.js";\n', "b.js": ""}, "main.js:1: cannot bundle"),
        (
            {
                "main.js": 'import { a } from "./b.js";\n',
                "b.js": 'import { c } from "./main.js";\n',
            },
            "an import cycle: main.js -> b.js -> main.js",
        ),
        ({"main.js": '\n\nimport { a } from "./gone.js";\n'}, "gone.js: no such module"),
        (
            {"main.js": 'import { a } from "lodash";\n'},
            "main.js:1: only relative imports are bundled, not 'lodash'",
        ),
        (
            {"main.js": 'import { a } from "../outside.js";\n'},
            "main.js:1: '../outside.js' is outside",
        ),
        (
            {"main.js": "const name = 'x.js';\nimport(name);\n"},
            "main.js:2: a dynamic import must name its module as a string literal",
        ),
        (
            {
                "main.js": 'import { a } from "./b.js";\nrun();\nimport { c } from "./b.js";\n',
                "b.js": "export const a = 1, c = 2;\n",
            },
            "main.js:2: code between import statements",
        ),
        (
            {"main.js": '"use strict";\n// why\nrun();\nimport { a } from "./b.js";\n', "b.js": ""},
            "main.js:3: code before an import statement",
        ),
        (
            {"main.js": 'import { a as } from "./b.js";\n', "b.js": ""},
            "main.js:1: cannot bundle the binding 'a as'",
        ),
    ],
)
def test_what_cannot_be_bundled_is_refused_naming_the_file_and_line(
    tmp_path: Path, files: dict[str, str], message: str
) -> None:
    write_program(tmp_path, files)
    with pytest.raises(BundleError, match=None) as refused:
        build_bundle(tmp_path, entry="main.js")
    assert message in str(refused.value)


@pytest.mark.parametrize(
    ("code", "kept"),
    [
        ("a = b / c / d; // import x", "a = b / c / d;"),
        ("x = /[/'\"`]/g.test(s) ? 1 : 2", "x =          .test(s) ? 1 : 2"),
        ("return /}/.test(s)", "return    .test(s)"),
        ("f(`a ${g(`b ${'}'}`)} c`, 'd')", "f(                      ,    )"),
        ("s = 'it\\'s'; t = \"a\\\"b\"", "s =        ; t =       "),
        ("/* one\nexport two */ k", "      \n              k"),
        ("y = (a) / 2 + [1] / 3", "y = (a) / 2 + [1] / 3"),
    ],
)
def test_comments_and_literals_are_blanked_and_code_is_kept(code: str, kept: str) -> None:
    blanked = blank_non_code(code)
    assert len(blanked) == len(code) and blanked.count("\n") == code.count("\n")
    assert blanked.rstrip() == kept.rstrip()
