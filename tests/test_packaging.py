"""One installed name (issue 29): the repository's folders are the
sub-packages of ``subcdm``, and a wheel installed in a clean venv outside the
repository runs the three commands a user starts with (the scenario files and
the robot processes included)."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tomllib
import zipfile

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SETUPTOOLS = tomllib.load(open(os.path.join(ROOT, "pyproject.toml"), "rb"))["tool"]["setuptools"]


def folder_of(package: str) -> str:
    """The repository folder a package is built from (package-dir)."""
    dirs = SETUPTOOLS["package-dir"]
    parts = package.split(".")
    for k in range(len(parts), 0, -1):
        head = ".".join(parts[:k])
        if head in dirs:
            return os.path.join(ROOT, dirs[head], *parts[k:])
    raise AssertionError(f"{package}: no package-dir entry")


def test_the_package_list_is_every_folder_with_an_init():
    listed = set(SETUPTOOLS["packages"])
    assert all(p == "subcdm" or p.startswith("subcdm.") for p in listed), listed
    found = set()
    for top, folder in SETUPTOOLS["package-dir"].items():
        for dirpath, dirs, files in os.walk(os.path.join(ROOT, folder)):
            dirs[:] = [d for d in dirs if d != "__pycache__"]
            if "__init__.py" in files:
                rel = os.path.relpath(dirpath, os.path.join(ROOT, folder))
                found.add(top if rel == "." else top + "." + rel.replace(os.sep, "."))
    # subcdm's own folder holds only its modules: its sub-packages are mapped
    assert listed == found, (sorted(listed - found), sorted(found - listed))
    for p in listed:
        assert os.path.isfile(os.path.join(folder_of(p), "__init__.py")), p


def test_nothing_is_importable_under_the_old_names():
    """In this (editable) install only subcdm is on the path: ``import agent``
    from outside the repository finds nothing."""
    code = ("import importlib.util as u, sys; "
            "print([n for n in ('core', 'agent', 'world', 'orchestrator') if u.find_spec(n)])")
    out = subprocess.run([sys.executable, "-c", code], cwd="/", capture_output=True,
                         text=True, check=True).stdout.strip()
    assert out == "[]", out


@pytest.fixture(scope="module")
def wheel_venv(tmp_path_factory):
    """``pip wheel .``, installed (with its dependencies, from the package
    index or pip's cache) into a venv made outside the repository."""
    base = tmp_path_factory.mktemp("wheel")
    # built from a copy of what the wheel is made of: setuptools writes build/
    # into the tree it builds
    src = base / "src"
    for name in ["pyproject.toml", "README.md", *SETUPTOOLS["package-dir"].values()]:
        from_ = os.path.join(ROOT, name)
        if os.path.isdir(from_):
            shutil.copytree(from_, src / name, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            os.makedirs(src, exist_ok=True)
            shutil.copy(from_, src / name)
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(base),
                    str(src)], check=True, capture_output=True, timeout=600)
    [wheel] = [f for f in os.listdir(base) if f.endswith(".whl")]
    venv = base / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=120)
    subprocess.run([str(venv / "bin" / "pip"), "install", "-q", "--disable-pip-version-check",
                    str(base / wheel)], check=True, capture_output=True, timeout=900)
    return base, venv, base / wheel


@pytest.mark.slow
def test_the_wheel_holds_one_top_level_name(wheel_venv):
    _, _, wheel = wheel_venv
    with zipfile.ZipFile(wheel) as z:
        names = z.namelist()
    tops = {n.split("/")[0] for n in names if not n.split("/")[0].endswith(".dist-info")}
    assert tops == {"subcdm"}, tops
    # the data: the scenarios and the package's own files
    assert "subcdm/orchestrator/experiments/scenarios/crash.toml" in names
    assert "subcdm/agent/controllers/leader.py" in names


@pytest.mark.slow
def test_the_installed_wheel_simulates_runs_and_reports(wheel_venv):
    base, venv, _ = wheel_venv
    work = base / "work"
    work.mkdir()
    subcdm = str(venv / "bin" / "subcdm")
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env["PATH"] = f"{venv / 'bin'}:/usr/bin:/bin"

    def sh(*argv, timeout=300):
        p = subprocess.run([subcdm, *argv], cwd=work, env=env, capture_output=True, text=True,
                           timeout=timeout)
        assert p.returncode == 0, (argv, p.stdout[-2000:], p.stderr[-2000:])
        return p

    # nothing of the repository on the path: the venv's subcdm is the wheel's
    where = subprocess.run([str(venv / "bin" / "python"), "-c",
                            "import subcdm.agent, subcdm.core; print(subcdm.agent.__file__)"],
                           cwd=work, env=env, capture_output=True, text=True, check=True)
    assert where.stdout.startswith(str(venv)), where.stdout
    sh("simulate", "--strategy", "leader", "--robots", "10", "--max-time", "5", "--seed", "3",
       "--out", "out", "--name", "sim")
    assert json.load(open(work / "out" / "sim.json"))["status"] == "complete"
    # the emulator: robot processes of the installed package over its embedded router
    sh("run", "--strategy", "distributed", "--robots", "4", "--max-time", "2", "--seed", "3",
       "--no-rrd", "--out", "out", "--name", "run", timeout=300)
    run = json.load(open(work / "out" / "run.json"))
    assert run["status"] == "complete", run.get("error")
    # a sweep of a built-in scenario (its TOML is package data), then its report
    sh("sweep", "--strategy", "swarm,leader", "--black", "0.40", "--robots", "10",
       "--max-time", "5", "--reps", "2", "--scenario", "crash", "--out", "s.jsonl", "--quiet")
    sh("report", "s.jsonl", "--out", "report")
    assert (work / "report" / "report.md").is_file()
    assert (work / "report" / "fidelity.md").is_file()
