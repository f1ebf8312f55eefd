"""The wheel: built from the checkout, it carries every module and the dashboard; installed in a venv of its own,
its ``rewardlab serve``, started outside the checkout, serves the dashboard at /.

The venv sees this environment's packages (torch and the rest are never downloaded), but not the editable
install of rewardlab: only the wheel's copy can be imported there, which the test checks.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import venv
import zipfile
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

import app.main
from tests.postgres_server import free_port
from tests.service_fixtures import FakeRunner, service_settings, wait_until

REPO = Path(__file__).resolve().parents[2]
FRONTEND = REPO / "frontend_static"
NOT_BUILT = ("docs/", "tests/", "benchmarks/")
"""Top-level folders of the checkout the build never reads (docs/ alone is some 60 MB): not copied."""


def checkout_files() -> list[str]:
    """The files a fresh clone would have, plus new ones not yet added (git ignores neither), minus
    :data:`NOT_BUILT`: what the wheel is built from."""
    listed = subprocess.run(
        ["git", "ls-files", "--cached", "--others", "--exclude-standard", "-z"],
        cwd=REPO,
        capture_output=True,
        text=True,
        check=True,
    ).stdout.split("\0")
    return sorted(
        name
        for name in listed
        if name and not name.startswith(NOT_BUILT) and (REPO / name).is_file()
    )


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The wheel of a copy of the checkout (building in the checkout would leave build/ there, whose stale
    files would end up in later wheels)."""
    source = tmp_path_factory.mktemp("source")
    for name in checkout_files():
        (source / name).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(REPO / name, source / name)
    out = tmp_path_factory.mktemp("dist")
    # No build isolation: the environment's setuptools builds it, nothing is downloaded.
    build = [sys.executable, "-m", "pip", "wheel", str(source), "--no-deps", "--no-build-isolation"]
    build += ["--no-index", "--quiet", "--wheel-dir", str(out)]
    subprocess.run(build, check=True, timeout=180)
    (built,) = out.glob("rewardlab-*.whl")
    return built


def test_the_wheel_carries_every_module_its_data_and_the_dashboard(wheel):
    carried = set(zipfile.ZipFile(wheel).namelist())
    expected = {name for name in checkout_files() if name.startswith(("app/", "core/"))}
    expected |= {
        "app/" + path.relative_to(REPO).as_posix() for path in FRONTEND.rglob("*") if path.is_file()
    }
    assert "app/frontend_static/index.html" in expected
    assert "app/frontend_static/vendor/uplot/uPlot.esm.js" in expected
    missing = sorted(expected - carried)
    assert not missing, f"missing from {wheel.name}: {missing}"
    assert not [name for name in carried if name.startswith("frontend_static/")]  # not top-level


def test_a_service_without_the_dashboard_refuses_to_start(tmp_path, monkeypatch):
    looked_at = (tmp_path / "installed", tmp_path / "checkout")
    looked_at[1].mkdir()  # a folder without index.html is no dashboard either
    monkeypatch.setattr(app.main, "FRONTEND_DIRS", looked_at)
    with pytest.raises(RuntimeError, match="the dashboard is missing") as error:
        app.main.create_app(service_settings(tmp_path), runner=FakeRunner())
    assert all(str(folder) in str(error.value) for folder in looked_at)


def venv_python(folder: Path) -> Path:
    return folder / ("Scripts/python.exe" if os.name == "nt" else "bin/python")


@pytest.fixture(scope="module")
def wheel_venv(wheel: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A venv with only the wheel installed in it, which sees this environment's other packages."""
    folder = tmp_path_factory.mktemp("venv")
    venv.create(folder, system_site_packages=True, with_pip=False)
    python = venv_python(folder)
    purelib = subprocess.run(
        [python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    # When this environment is itself a venv, --system-site-packages reaches the base interpreter's packages
    # only: list this environment's import folders too, but the checkout. The folders of a .pth file come
    # after the venv's own site-packages, and the .pth files in them (the editable install's finder among
    # them) are not run.
    ours = [
        entry
        for entry in dict.fromkeys(os.path.abspath(entry) for entry in sys.path if entry)
        if Path(entry).is_dir() and (Path(entry) / "app").resolve() != REPO / "app"
    ]
    (Path(purelib) / "outer-environment.pth").write_text("".join(f"{path}\n" for path in ours))
    # The venv's pip is this environment's (reached by the .pth); a rewardlab installed outside the venv
    # (the editable one) is left alone: pip uninstalls nothing outside the environment it installs into.
    install = [python, "-m", "pip", "install", "--no-deps", "--force-reinstall", "--no-index"]
    install += ["--quiet", "--disable-pip-version-check", str(wheel)]
    subprocess.run(install, check=True, timeout=120)
    return folder


def outside_env() -> dict[str, str]:
    """This environment's variables, less what could point Python or the service elsewhere."""
    return {
        name: value
        for name, value in os.environ.items()
        if not name.startswith(("REWARDLAB_", "PYTHON"))
    }


@pytest.fixture
def outside(tmp_path: Path) -> Path:
    """A working directory outside the checkout (``import app`` must not find the checkout's)."""
    folder = tmp_path / "elsewhere"
    folder.mkdir()
    assert REPO not in folder.resolve().parents
    return folder


def test_the_venv_imports_the_wheels_copy(wheel_venv, outside):
    # Not app.main, whose imports (torch, mujoco...) take seconds: the service test runs it.
    printed = subprocess.run(
        [venv_python(wheel_venv), "-c", "import app; print(app.__file__)"],
        cwd=outside,
        env=outside_env(),
        capture_output=True,
        text=True,
        check=True,
        timeout=60,
    ).stdout
    module = Path(printed.strip()).resolve()
    assert wheel_venv.resolve() in module.parents, module
    index = module.parent / "frontend_static" / "index.html"  # app.main.FRONTEND_DIRS[0]
    assert index.read_bytes() == (FRONTEND / "index.html").read_bytes()


@pytest.fixture
def served(wheel_venv: Path, outside: Path, tmp_path: Path) -> Iterator[str]:
    """The venv's ``rewardlab serve`` on a free loopback port, on a fresh SQLite file; its URL."""
    port = free_port()
    url = f"http://127.0.0.1:{port}"
    log = tmp_path / "serve.log"
    script = wheel_venv / ("Scripts/rewardlab.exe" if os.name == "nt" else "bin/rewardlab")
    command = [script, "serve", "--host", "127.0.0.1", "--port", str(port), "--no-viewer"]
    command += ["--db", str(tmp_path / "app.db"), "--artifact-root", str(tmp_path / "runs")]
    with log.open("wb") as output:
        server = subprocess.Popen(
            command, cwd=outside, env=outside_env(), stdout=output, stderr=subprocess.STDOUT
        )
    try:

        def up() -> bool:
            if server.poll() is not None:
                raise AssertionError(
                    f"rewardlab serve exited {server.returncode}:\n{log.read_text()}"
                )
            try:
                return httpx.get(url + "/api/health", timeout=1).status_code == 200
            except httpx.TransportError:
                return False

        try:
            wait_until(up, timeout=60, interval=0.2)
        except AssertionError as error:
            raise AssertionError(f"{error}\n{log.read_text()}") from None
        yield url
    finally:
        server.terminate()
        try:
            server.wait(timeout=10)
        except subprocess.TimeoutExpired:
            server.kill()
            server.wait()


def test_the_installed_service_serves_the_dashboard(served):
    index = (FRONTEND / "index.html").read_text()
    page = httpx.get(served + "/", timeout=10)
    assert page.status_code == 200
    assert page.text == index
    vendored = re.findall(r'(?:href|src)="(vendor/[^"]+)"', index)
    assert "vendor/uplot/uPlot.min.css" in vendored
    for asset in [*vendored, "vendor/uplot/uPlot.esm.js"]:
        response = httpx.get(f"{served}/{asset}", timeout=10)
        assert response.status_code == 200, asset
        assert response.content == (FRONTEND / asset).read_bytes(), asset
    # The page's code: the installed modules, uPlot's among them, joined by the installed service.
    bundle = httpx.get(f"{served}/dashboard.js", timeout=10)
    assert bundle.status_code == 200
    assert 'factories.set("vendor/uplot/uPlot.esm.js"' in bundle.text
    assert 'factories.set("pages/run.js"' in bundle.text
