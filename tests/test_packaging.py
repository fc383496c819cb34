"""The package as users install it: the wheel's contents and metadata (licence, a
description that reads on its own, sample jobs, shaders, entry points), extras that
match the commands, `tsuya demo --jobs`, and `bench --fit-model` never writing into an
installed package."""

from __future__ import annotations

import email
import json
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from tests.support.paths import ROOT

tomllib = pytest.importorskip("tomllib")  # Python 3.11+


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("wheel")
    # pip builds a local folder in place: a build/ left by an earlier build would carry
    # files since removed from the package into the wheel
    import shutil

    shutil.rmtree(ROOT / "build", ignore_errors=True)
    r = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(d), str(ROOT)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    (w,) = d.glob("tsuya-*.whl")
    return w


def test_wheel_contents_and_metadata(wheel):
    from tsuya import __version__

    z = zipfile.ZipFile(wheel)
    names = set(z.namelist())
    dist = f"tsuya-{__version__}.dist-info"
    meta = email.message_from_bytes(z.read(f"{dist}/METADATA"))
    assert meta["Version"] == __version__
    assert meta["License-Expression"] == "Apache-2.0"
    assert f"{dist}/licenses/LICENSE" in names
    assert "Apache License" in z.read(f"{dist}/licenses/LICENSE").decode()
    classifiers = meta.get_all("Classifier")
    assert "Topic :: Multimedia :: Graphics :: 3D Rendering" in classifiers
    body = meta.get_payload()
    assert body.startswith("# Tsuya") and "../shared" not in body and "](docs/" not in body
    assert "pip install 'tsuya[farm]'" in body
    extras = set(meta.get_all("Provides-Extra"))
    assert {"service", "farm", "inspect", "bench", "all", "test"} <= extras
    for f in (
        "tsuya/demo/jobs/turntable.json",
        "tsuya/demo/jobs/light_sweep.json",
        "tsuya/demo/jobs/keys/hair_band.json",
        "tsuya/demo/jobs/openjd/tsuya_render.yaml",
        "tsuya/shaders/shade.frag",
        "tsuya/web/static/index.html",
        "tsuya/quality/model.json",
        "tsuya/__main__.py",
    ):
        assert f in names, f
    assert not [n for n in names if n.startswith(("tests/", "jobs/")) or "/assets/" in n]
    # the shared Godette's job renders only beside a checkout
    assert not [n for n in names if "godette" in n]
    assert "tsuya/demo/jobs/avatar_turntable.json" in names
    entry = z.read(f"{dist}/entry_points.txt").decode()
    assert "tsuya = tsuya.cli:main" in entry and "tsuya = tsuya.farm.pytest_plugin" in entry


def test_extras_hold_what_the_commands_need():
    """Each command's up-front needs (cli.NEEDS) are in the extra its error names."""
    from packaging.requirements import Requirement

    from tsuya.cli import EXTRAS, NEEDS

    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    dist_of = {"python_multipart": "python-multipart", "flip_evaluator": "flip-evaluator"}
    dist_of.update(pydantic_settings="pydantic-settings", prometheus_client="prometheus-client")
    for extra, modules in NEEDS.values():
        for m in modules:
            names = m if isinstance(m, tuple) else (m,)
            # matplotlib: farm and bench; the ray casters: inspect and bench
            assert all(EXTRAS[n] in (extra, "farm", "inspect") for n in names)
            reqs = {Requirement(r).name for r in project["optional-dependencies"][extra]}
            assert any(dist_of.get(n, n) in reqs for n in names), (names, extra)
    base = {Requirement(r).name for r in project["dependencies"]}
    assert "glcontext" not in base and "networkx" not in base  # moderngl / trimesh bring them


def test_demo_writes_the_sample_jobs_and_assets(tmp_path):
    """`tsuya demo --jobs DIR` writes the sample jobs that can render in DIR, with every
    file they name; a job that cannot (the shared Godette's, from a checkout: its mesh is
    ../shared) is left out with a line saying why."""
    exe = [str(Path(sys.executable).with_name("tsuya"))]
    r = subprocess.run([*exe, "demo", "--jobs", tmp_path / "demo"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    d = tmp_path / "demo"
    jobs = sorted(p.name for p in d.glob("*.json"))
    assert jobs == ["avatar_turntable.json", "light_sweep.json", "turntable.json"]
    godettes = sorted(p.name for p in (ROOT / "jobs").glob("godette*.json"))
    if godettes:  # the checkout's package data: one line for each, saying why
        lines = r.stderr.splitlines()
        assert [ln.split(":")[0] for ln in lines] == godettes
        for ln in lines:
            assert ": not written, it cannot render in " in ln
            assert "mesh.path: file not found" in ln
    for f in (
        "turntable.json",
        "light_sweep.json",
        "avatar_turntable.json",
        "keys/avatar_hair_band.json",
        "assets/sparkle.png",
        "assets/avatar_vrm0.vrm",
        "keys/hair_band.json",
        "keys/sparkle.json",
        "openjd/tsuya_render.yaml",
        "assets/head.glb",
        "assets/hair_band.png",
    ):
        assert (d / f).is_file(), f
    assert json.loads((d / "turntable.json").read_text()) == json.loads(
        (ROOT / "jobs" / "turntable.json").read_text()
    )
    r = subprocess.run(
        [*exe, "render", d / "light_sweep.json", "--frames", "1", "--quiet"],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    assert (d / "out" / "light_sweep" / "light_sweep.0001.png").is_file()


def test_fit_model_never_writes_into_an_installed_package(tmp_path, monkeypatch):
    from tsuya import cli
    from tsuya.quality import model as quality_model

    assert cli._model_path(tmp_path) == quality_model.MODEL_FILE  # a checkout: the source tree
    installed = Path("/usr/lib/python3/site-packages/tsuya/quality/model.json")
    monkeypatch.setattr(quality_model, "MODEL_FILE", installed)
    assert cli._model_path(tmp_path) == tmp_path / "model.json"


def test_sdist_builds_carries_the_package_data_and_passes_twine(tmp_path, wheel):
    """The sdist (uv build, as `make dist`) holds the files behind the package's links
    (shaders/, demo/jobs/ are links to the top-level folders), a wheel built from it
    holds the same files as one built from the checkout, and twine's check passes."""
    import shutil
    import tarfile

    uv = shutil.which("uv", path=str(Path(sys.executable).parent)) or shutil.which("uv")
    if uv is None:
        pytest.skip("uv not installed (make setup installs it)")
    dist = tmp_path / "dist"
    r = subprocess.run(
        [uv, "build", "-q", "--sdist", "-o", dist, ROOT],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    (sdist,) = dist.glob("tsuya-*.tar.gz")
    with tarfile.open(sdist) as t:
        members = {m.name.split("/", 1)[1]: m for m in t.getmembers() if "/" in m.name}
        frag = members["service/tsuya/shaders/shade.frag"]
        assert (
            frag.isfile()
            and t.extractfile(frag).read() == (ROOT / "shaders/shade.frag").read_bytes()
        )
        assert members["service/tsuya/demo/jobs/avatar_turntable.json"].isfile()
    r = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", dist, sdist],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    (from_sdist,) = dist.glob("tsuya-*.whl")
    names = lambda w: sorted(n for n in zipfile.ZipFile(w).namelist() if not n.endswith("RECORD"))
    assert names(from_sdist) == names(wheel)
    r = subprocess.run(
        [
            uv,
            "tool",
            "run",
            "-q",
            "--from",
            "twine>=6",
            "twine",
            "check",
            "--strict",
            sdist,
            from_sdist,
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert r.returncode == 0 and r.stdout.count("PASSED") == 2, r.stdout + r.stderr
