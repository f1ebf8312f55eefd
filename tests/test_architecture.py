"""Boundary rules: core knows nothing of the web or storage; app uses only core's public API."""

import ast
from pathlib import Path

import core

ROOT = Path(__file__).resolve().parents[1]
FORBIDDEN_IN_CORE = {
    "app",
    "fastapi",
    "starlette",
    "sqlalchemy",
    "pydantic_settings",
    "uvicorn",
    "viser",
}


def _imports(path: Path) -> list[tuple[str, int, list[str]]]:
    tree = ast.parse(path.read_text())
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(alias.name, node.lineno, []) for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module:
            found.append((node.module, node.lineno, [alias.name for alias in node.names]))
    return found


def test_core_imports_no_web_or_storage_library():
    offenders = [
        f"{path.relative_to(ROOT)}:{line} imports {module}"
        for path in (ROOT / "core").rglob("*.py")
        for module, line, _ in _imports(path)
        if module.split(".")[0] in FORBIDDEN_IN_CORE
    ]
    assert not offenders, offenders


def test_app_uses_only_cores_public_api():
    offenders = []
    for path in (ROOT / "app").rglob("*.py"):
        for module, line, names in _imports(path):
            if module.startswith("core."):
                offenders.append(f"{path.relative_to(ROOT)}:{line} imports {module}")
            elif module == "core":
                offenders += [
                    f"{path.relative_to(ROOT)}:{line} imports core.{n}"
                    for n in names
                    if n not in core.__all__
                ]
    assert not offenders, offenders


def test_core_public_api_names_exist():
    for name in core.__all__:
        assert hasattr(core, name), name


def _modules_after(code: str) -> set[str]:
    """The top-level packages a fresh interpreter has imported after running ``code``."""
    import subprocess
    import sys

    out = subprocess.run(
        [sys.executable, "-c", f"{code}\nimport sys; print(' '.join(sys.modules))"],
        capture_output=True,
        text=True,
        check=True,
        cwd=ROOT,
    ).stdout
    return {name.split(".")[0] for name in out.split()}


HEAVY = {"torch", "gymnasium", "mujoco", "numpy", "sqlalchemy", "pydantic", "fastapi"}


def test_the_cli_parser_and_cores_registries_import_nothing_heavy():
    # What makes `rewardlab --help` and an argument error answer at once (issue 17).
    loaded = _modules_after(
        "import core\n"
        "core.METHODS, core.EXPERIMENTS, core.PPOConfig, core.list_env_ids(), core.HELPER_PRESETS\n"
        "from app.cli import build_parser\n"
        "build_parser().format_help()"
    )
    assert not loaded & HEAVY, sorted(loaded & HEAVY)
    # Reaching the envs registers RewardLab's own ids with Gymnasium, as `import core` once did.
    loaded = _modules_after(
        "import core, gymnasium\n"
        "core.make_env\n"
        "assert 'ContinuousCartPole-v0' in gymnasium.registry"
    )
    assert "gymnasium" in loaded


def test_every_public_name_of_core_is_listed_once_for_lazy_import():
    from core import _PUBLIC

    assert sorted(_PUBLIC) == sorted(core.__all__)


def test_each_methods_transform_is_a_reward_transform():
    from core.rl.transform import RewardTransform

    for spec in core.METHODS.values():
        module, _, name = spec.transform.partition(":")
        transform_cls = getattr(__import__(module, fromlist=[name]), name)
        assert issubclass(transform_cls, RewardTransform), spec.id


def test_no_public_name_of_a_lazy_package_is_also_one_of_its_modules():
    # Importing a submodule binds it on its package under its own name, which would hide a lazily imported
    # public name of the same spelling (core.train the function vs a module core/train.py).
    import pkgutil

    import core.rewards

    for package in (core, core.rewards):
        modules = {m.name for m in pkgutil.iter_modules(package.__path__)}
        assert not modules & set(package.__all__), (
            package.__name__,
            modules & set(package.__all__),
        )
