"""The dashboard's files served from memory (app/dashboard_files.py): as on disk, revalidated, never outside."""

from __future__ import annotations

import os
import re
import warnings
from pathlib import Path

import pytest
from starlette.applications import Starlette
from starlette.routing import Mount

from app.dashboard_files import DashboardFiles
from app.main import find_frontend_dir

with warnings.catch_warnings():
    warnings.filterwarnings("ignore", message=".*starlette.testclient.*")
    from fastapi.testclient import TestClient


@pytest.fixture
def site(tmp_path: Path) -> Path:
    (tmp_path / "pages").mkdir()
    (tmp_path / "index.html").write_text("<!doctype html><title>home</title>")
    (tmp_path / "app.js").write_text("export const a = 1;\n")
    (tmp_path / "pages" / "run.js").write_text("export const b = 2;\n")
    (tmp_path / "style.css").write_text("body{}")
    (tmp_path / "favicon.svg").write_text("<svg/>")
    (tmp_path.parent / "secret.txt").write_text("outside")
    return tmp_path


def client_of(directory: Path) -> TestClient:
    return TestClient(Starlette(routes=[Mount("/", DashboardFiles(directory))]))


def test_every_dashboard_file_is_served_as_it_is_on_disk_with_its_type():
    directory = find_frontend_dir()
    client = client_of(directory)
    files = [p for p in directory.rglob("*") if p.is_file()]
    assert len(files) > 20
    for path in files:
        response = client.get("/" + path.relative_to(directory).as_posix())
        assert response.status_code == 200 and response.content == path.read_bytes(), path
        if (
            path.suffix == ".js"
        ):  # a module script needs a JavaScript type, whatever the mime database says
            assert response.headers["content-type"] == "text/javascript; charset=utf-8"
    assert client.get("/").content == (directory / "index.html").read_bytes()


def test_folders_serve_their_index_and_what_is_missing_or_outside_is_404(site: Path):
    client = client_of(site)
    assert client.get("/").text.startswith("<!doctype html>")
    assert client.get("/index.html").headers["content-type"].startswith("text/html")
    assert client.get("/style.css").headers["content-type"] == "text/css; charset=utf-8"
    assert client.get("/pages/run.js").text == "export const b = 2;\n"
    for missing in (
        "/nope.js",
        "/pages",
        "/../secret.txt",
        "/%2e%2e/secret.txt",
        "/pages/../../secret.txt",
    ):
        assert client.get(missing).status_code == 404, missing
    refused = client.post("/app.js")
    assert refused.status_code == 405 and refused.headers["allow"] == "GET, HEAD"
    assert (
        client.options("/nope").status_code == 404
    )  # a path nothing serves (API paths: test_api_contract)
    head = client.head("/app.js")
    assert (
        head.status_code == 200 and head.content == b"" and head.headers["content-length"] == "20"
    )


def test_browsers_revalidate_and_an_edited_file_is_served_as_edited(site: Path):
    client = client_of(site)
    first = client.get("/app.js")
    assert first.headers["cache-control"] == "no-cache"
    etag = first.headers["etag"]
    assert client.get("/app.js", headers={"If-None-Match": etag}).status_code == 304
    path = site / "app.js"
    path.write_text("export const a = 3;\n")
    stat = path.stat()
    os.utime(
        path, ns=(stat.st_atime_ns, stat.st_mtime_ns + 1_000_000_000)
    )  # a later modification time
    edited = client.get("/app.js", headers={"If-None-Match": etag})
    assert edited.status_code == 200 and edited.text == "export const a = 3;\n"
    assert edited.headers["etag"] != etag


def test_the_bundle_is_built_from_the_modules_and_again_when_one_changes(site: Path):
    (site / "app.js").write_text('import { b } from "./pages/run.js";\nexport const a = b;\n')
    client = client_of(site)
    first = client.get("/dashboard.js")
    assert first.status_code == 200
    assert first.headers["content-type"] == "text/javascript; charset=utf-8"
    assert 'factories.set("pages/run.js"' in first.text and "const b = 2;" in first.text
    assert first.text.endswith("//# sourceMappingURL=dashboard.js.map\n")
    source_map = client.get("/dashboard.js.map").json()
    assert [s["map"]["sources"] for s in source_map["sections"]] == [["pages/run.js"], ["app.js"]]
    etag = first.headers["etag"]
    assert client.get("/dashboard.js", headers={"If-None-Match": etag}).status_code == 304
    path = site / "pages" / "run.js"
    path.write_text("export const b = 3;\n")
    stat = path.stat()
    os.utime(path, ns=(stat.st_atime_ns, stat.st_mtime_ns + 1_000_000_000))
    edited = client.get("/dashboard.js", headers={"If-None-Match": etag})
    assert edited.status_code == 200 and "const b = 3;" in edited.text


def test_the_dashboard_page_loads_its_code_as_one_bundle():
    index = (find_frontend_dir() / "index.html").read_text()
    scripts = re.findall(r"<script[^>]*\bsrc=\"([^\"]+)\"", index)
    assert scripts == ["dashboard.js"]
    assert "modulepreload" not in index
    bundle = client_of(find_frontend_dir()).get("/dashboard.js")
    assert bundle.status_code == 200 and 'factories.set("pages/run.js"' in bundle.text
