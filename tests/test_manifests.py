"""The packages' manifests against their code: every import declared, keys that rosdep knows, no
dependency cycle, and the venv's install layout equal to a colcon install's."""

from __future__ import annotations

import ast
import importlib.util
import re
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "ros2_ws" / "src"
PACKAGES = sorted(p.parent.name for p in SRC.glob("*/package.xml"))
PYTHON_PACKAGES = [p for p in PACKAGES if (SRC / p / "setup.py").exists()]
DEP_TAGS = ("depend", "build_depend", "buildtool_depend", "build_export_depend", "exec_depend", "test_depend")
RUN_TAGS = ("depend", "exec_depend")

# Python import -> rosdep key (rosdep/python.yaml); ROS packages import under their own name.
SYSTEM_KEYS = {
    "numpy": "python3-numpy", "yaml": "python3-yaml", "cv2": "python3-opencv", "matplotlib": "python3-matplotlib",
    "numba": "python3-numba", "pytest": "python3-pytest", "scipy": "python3-scipy",
    "hypothesis": "python3-hypothesis", "websockets": "python3-websockets",
}
# Python import -> PyPI name, for libraries rosdep has no key for (stated in a package.xml comment).
PIP_ONLY = {"mcap": "mcap", "mcap_ros2": "mcap-ros2-support", "zstandard": "zstandard", "lz4": "lz4",
            "rosbags": "rosbags", "foxglove": "foxglove-sdk"}


def known_keys() -> set[str]:
    lines = (ROOT / "tests" / "data" / "rosdep_keys.txt").read_text().splitlines()
    return {ln.split()[1] for ln in lines if ln.strip() and not ln.startswith("#")}


def manifest(pkg: str) -> ET.Element:
    return ET.parse(SRC / pkg / "package.xml").getroot()


def deps(pkg: str, tags: tuple[str, ...] = DEP_TAGS) -> set[str]:
    root = manifest(pkg)
    return {e.text.strip() for t in tags for e in root.findall(t)}


def imports(files: list[Path]) -> dict[str, list[str]]:
    """Top-level modules imported anywhere in the files (function-level imports included)."""
    out: dict[str, list[str]] = {}
    for f in files:
        for node in ast.walk(ast.parse(f.read_text(encoding="utf-8"))):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            for n in names:
                top = n.split(".")[0]
                if top not in sys.stdlib_module_names:
                    out.setdefault(top, []).append(f.relative_to(SRC).as_posix())
    return out


def key_of(module: str) -> str | None:
    """The manifest key an import needs; None for a pip-only library."""
    if module in PIP_ONLY:
        return None
    return SYSTEM_KEYS.get(module, module)


def runtime_files(pkg: str) -> list[Path]:
    files = list((SRC / pkg / pkg).rglob("*.py")) if (SRC / pkg / pkg).is_dir() else []
    return files + list((SRC / pkg / "launch").glob("*.py"))


@pytest.mark.parametrize("pkg", PACKAGES)
def test_manifest_is_complete_format_3(pkg):
    root = manifest(pkg)
    assert root.tag == "package" and root.get("format") == "3"
    assert root.findtext("name") == pkg
    assert re.fullmatch(r"\d+\.\d+\.\d+", root.findtext("version") or "")
    assert (root.findtext("description") or "").strip()
    assert root.find("maintainer") is not None and "@" in root.find("maintainer").get("email", "")
    assert (root.findtext("license") or "").strip()
    build_type = root.findtext("export/build_type")
    assert build_type == ("ament_python" if (SRC / pkg / "setup.py").exists() else "ament_cmake")
    for tag in DEP_TAGS:
        names = [e.text.strip() for e in root.findall(tag)]
        assert len(names) == len(set(names)), f"{pkg}: {tag} repeated"


@pytest.mark.parametrize("pkg", PYTHON_PACKAGES)
def test_every_runtime_import_is_declared(pkg):
    declared = deps(pkg, RUN_TAGS)
    missing = {}
    for module, where in imports(runtime_files(pkg)).items():
        key = key_of(module)
        if module != pkg and key is not None and key not in declared:
            missing[key] = where[:3]
    assert not missing, f"{pkg}/package.xml lacks exec_depend for {missing}"


@pytest.mark.parametrize("pkg", PYTHON_PACKAGES)
def test_every_test_import_is_declared(pkg):
    declared = deps(pkg, RUN_TAGS + ("test_depend",))
    missing = {}
    for module, where in imports(list((SRC / pkg / "test").rglob("*.py"))).items():
        key = key_of(module)
        if module != pkg and key is not None and key not in declared:
            missing[key] = where[:3]
    assert not missing, f"{pkg}/package.xml lacks test_depend for {missing}"


@pytest.mark.parametrize("pkg", PYTHON_PACKAGES)
def test_pip_only_libraries_are_stated(pkg):
    """A library with no rosdep key is named in a comment of the manifest, in requirements.txt and in the README."""
    used = {m for m in imports(runtime_files(pkg) + list((SRC / pkg / "test").rglob("*.py"))) if m in PIP_ONLY}
    xml_text = (SRC / pkg / "package.xml").read_text()
    comments = " ".join(re.findall(r"<!--(.*?)-->", xml_text, re.S))
    requirements = (ROOT / "requirements.txt").read_text()
    readme = (ROOT / "README.md").read_text()
    for m in used:
        name = PIP_ONLY[m]
        assert re.search(rf"\b{re.escape(name)}\b", comments), f"{pkg}: pip-only {name} not stated in package.xml"
        assert re.search(rf"^{re.escape(name)}\b", requirements, re.M) or m == "lz4", f"{name} not in requirements"
        assert name in readme, f"{name} is not in the README"


def test_every_key_is_a_rosdep_key_or_a_workspace_package():
    keys = known_keys()
    unknown = {pkg: sorted(d for d in deps(pkg) if d not in keys and d not in PACKAGES) for pkg in PACKAGES}
    assert not any(unknown.values()), f"keys rosdep does not know: {unknown}"
    assert "python3-zstandard" not in keys  # the list is the checked one, not a wish list


def test_no_dependency_cycle_between_the_packages():
    """All dependency kinds count: colcon orders the packages by build, run and test dependencies."""
    graph = {p: {d for d in deps(p) if d in PACKAGES} for p in PACKAGES}
    state: dict[str, int] = {}

    def visit(p: str, path: list[str]) -> None:
        state[p] = 1
        for d in sorted(graph[p]):
            if state.get(d) == 1:
                raise AssertionError("dependency cycle: " + " -> ".join([*path[path.index(d):], d]))
            if d not in state:
                visit(d, [*path, d])
        state[p] = 2

    for p in PACKAGES:
        if p not in state:
            visit(p, [p])
    # the cycle checker itself: it finds a planted one
    graph["par4_description"].add("par4_bringup")
    state.clear()
    with pytest.raises(AssertionError, match="cycle"):
        for p in PACKAGES:
            if p not in state:
                visit(p, [p])


def _data_files(pkg: str) -> list[tuple[str, list[str]]]:
    spec = importlib.util.spec_from_file_location("install_data_files", ROOT / "scripts" / "install_data_files.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.data_files(SRC / pkg)


@pytest.mark.parametrize("pkg", PYTHON_PACKAGES)
def test_the_venv_holds_what_colcon_installs(pkg):
    """Each data file of setup.py is where colcon would put it (sys.prefix is the install prefix)."""
    entries = _data_files(pkg)
    assert ("share/" + pkg, ["package.xml"]) in entries
    for dest, files in entries:
        for f in files:
            target = Path(sys.prefix) / dest / Path(f).name
            assert target.exists(), f"{target} missing (colcon installs {f} there)"
            assert target.read_bytes() == (SRC / pkg / f).read_bytes()


def test_the_launch_file_is_installed(monkeypatch):
    """Found the way ``ros2 launch`` finds it: the ament index of the prefix (the venv)."""
    from ament_index_python.packages import get_package_share_directory

    monkeypatch.setenv("AMENT_PREFIX_PATH", sys.prefix)

    share = Path(get_package_share_directory("par4_bringup"))
    assert (share / "launch" / "par4_demo.launch.py").exists()
    assert (Path(get_package_share_directory("par4_runtime")) / "config" / "fastdds.xml").exists()
