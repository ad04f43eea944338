"""Packaging: colcon build of the ament_python package, and package.xml against the imports."""

from __future__ import annotations

import ast
import json
import os
import re
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from conftest import require_module, require_path

REPO = Path(__file__).resolve().parents[1]

# import name -> rosdep key. ROS packages are their own keys; the python3-* keys are those of
# ros/rosdistro rosdep/python.yaml, the *-pip keys those of rosdep/gt_twin.yaml.
ROSDEP_KEYS = {
    "numpy": "python3-numpy",
    "scipy": "python3-scipy",
    "numba": "python3-numba",
    "yaml": "python3-yaml",
    "matplotlib": "python3-matplotlib",
    "tqdm": "python3-tqdm",
    "cryptography": "python3-cryptography",
    "mcap": "python3-mcap-pip",
    "mcap_ros2": "python3-mcap-ros2-support-pip",
    "zstandard": "python3-zstandard-pip",
    "rosbags": "python3-rosbags-pip",
    "dask": "python3-dask-distributed-pip",
    "distributed": "python3-dask-distributed-pip",
    "hypothesis": "python3-hypothesis",
    "pytest": "python3-pytest",
    "setuptools": "python3-setuptools",
}
ROS_PACKAGES = {"rclpy", "std_msgs", "sensor_msgs", "diagnostic_msgs", "std_srvs",
                "rcl_interfaces", "builtin_interfaces", "lifecycle_msgs", "ament_index_python",
                "launch", "launch_ros"}
# PyPI name (setup.py install_requires) -> import name
REQUIREMENT_IMPORTS = {"pyyaml": "yaml", "mcap-ros2-support": "mcap_ros2"}


def _depends(kind: str) -> set[str]:
    root = ET.parse(REPO / "package.xml").getroot()
    return {e.text.strip() for e in root.iter(kind) if e.text}


def _third_party_imports(paths: list[Path]) -> dict[str, list[str]]:
    """Top-level modules imported (absolute imports, at any depth) -> files importing them."""
    found: dict[str, list[str]] = {}
    for path in paths:
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            else:
                continue
            for name in names:
                top = name.split(".")[0]
                if top in sys.stdlib_module_names or top in ("gt_twin", "__future__"):
                    continue
                found.setdefault(top, []).append(str(path.relative_to(REPO)))
    return found


def _key(module: str) -> str | None:
    return module if module in ROS_PACKAGES else ROSDEP_KEYS.get(module)


def test_package_xml_covers_every_import_of_the_installed_package() -> None:
    """What `rosdep install` needs: every third-party import has an exec_depend key."""
    assert ET.parse(REPO / "package.xml").getroot().get("format") == "3"
    files = sorted((REPO / "gt_twin").rglob("*.py")) + sorted((REPO / "launch").glob("*.py"))
    imports = _third_party_imports(files)
    assert {"rclpy", "numpy", "mcap", "launch_ros"} <= set(imports)  # the scan sees them
    exec_keys = _depends("exec_depend")
    unmapped = {m: f for m, f in imports.items() if _key(m) is None}
    assert not unmapped, f"imports without a known rosdep key: {unmapped}"
    missing = {m: _key(m) for m in imports if _key(m) not in exec_keys}
    assert not missing, f"imports whose key is not an exec_depend of package.xml: {missing}"


def test_package_xml_covers_setup_requirements_and_test_imports() -> None:
    setup_py = (REPO / "setup.py").read_text()
    block = re.search(r"install_requires=\[(.*?)\]", setup_py, re.S).group(1)
    required = [re.split(r"[<>=!~ \[]", r.strip().strip('"'))[0]
                for r in block.split(",") if r.strip()]
    assert "mcap" in required and "numba" in required
    exec_keys = _depends("exec_depend")
    for name in required:
        module = REQUIREMENT_IMPORTS.get(name.lower(), name.lower())
        assert _key(module) in exec_keys, name
    # the tests' own third-party imports are test_depends (or exec_depends)
    tests = _third_party_imports(sorted((REPO / "test").glob("test_*.py")))
    keys = exec_keys | _depends("test_depend") | _depends("buildtool_depend")
    optional = {"cantera", "colcon"}  # required in CI via conftest (requirements-dev)
    local = {p.stem for p in (REPO / "test").glob("*.py")}  # the tests' helper modules
    missing = {m for m in tests if m not in optional | local and _key(m) not in keys}
    assert not missing, f"test imports without a package.xml key: {missing}"
    # every *-pip key used is defined in the project's rosdep file
    import yaml

    defined = set(yaml.safe_load((REPO / "rosdep/gt_twin.yaml").read_text()))
    used = {k for k in exec_keys | _depends("test_depend") if k.endswith("-pip")}
    assert used and used <= defined, used - defined


def test_license_file_is_the_apache_license() -> None:
    root = ET.parse(REPO / "package.xml").getroot()
    (lic,) = list(root.iter("license"))
    assert lic.text == "Apache-2.0" and lic.get("file") == "LICENSE"
    text = (REPO / "LICENSE").read_text()
    assert "Apache License" in text and "Version 2.0, January 2004" in text
    assert "END OF TERMS AND CONDITIONS" in text and len(text) > 10_000  # the full text


def _env_without_numba_cache_dir() -> dict[str, str]:
    """The environment with numba's cache in its default place (the installed package's)."""
    return {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR",
                                                              "GT_TWIN_SKIP_WARMUP")}


@pytest.fixture(scope="module")
def colcon_install(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``colcon build`` of the repository into a temporary workspace; returns install/.
    The build runs `gt-twin warmup` on the installed copy (setup.py): ~1-2 min compile."""
    require_module("colcon", "colcon-core (requirements-dev.txt)")
    ws = tmp_path_factory.mktemp("ws")
    colcon = Path(sys.executable).with_name("colcon")
    cmd = [str(colcon) if colcon.exists() else "colcon", "--log-base", str(ws / "log"),
           "build", "--base-paths", str(REPO), "--build-base", str(ws / "build"),
           "--install-base", str(ws / "install")]
    run = subprocess.run(cmd, cwd=ws, capture_output=True, text=True, timeout=1200,
                         env=_env_without_numba_cache_dir())
    assert run.returncode == 0, run.stdout + run.stderr
    assert "1 package finished" in run.stdout, run.stdout  # only gt_twin was discovered
    return ws / "install"


def test_colcon_build_installs_the_nodes_and_the_ament_index(colcon_install: Path) -> None:
    prefix = colcon_install / "gt_twin"
    assert (prefix / "share/ament_index/resource_index/packages/gt_twin").is_file()
    assert (prefix / "share/gt_twin/package.xml").is_file()
    assert (prefix / "share/gt_twin/LICENSE").is_file()
    assert (prefix / "share/gt_twin/config/twin.yaml").is_file()
    site = next((prefix / "lib").glob("python3*/site-packages"))
    nodes = ["twin_node", "recorder_node"]
    if (REPO / "gt_twin/nodes/calibrator_node.py").exists():  # someone else's module
        nodes.append("calibrator_node")
    for name in nodes:
        exe = prefix / "lib/gt_twin" / name
        assert exe.is_file() and os.access(exe, os.X_OK), exe
        assert (site / f"gt_twin/nodes/{name}.py").is_file()
    fleet = prefix / "lib/gt_twin/twin_fleet"  # N units' twins in one process
    assert fleet.is_file() and os.access(fleet, os.X_OK)
    assert (site / "gt_twin/nodes/fleet.py").is_file()
    for launch in ("twin.launch.py", "fleet.launch.py"):
        assert (prefix / "share/gt_twin/launch" / launch).is_file(), launch
    # the installed twin_node module is the one the executable imports (from the prefix)
    env = {**os.environ, "PYTHONPATH": str(site)}
    probe = subprocess.run([sys.executable, "-c", "import gt_twin.nodes.twin_node as m; "
                            "print(m.__file__); print(callable(m.main))"], env=env,
                           capture_output=True, text=True, timeout=120, cwd=colcon_install)
    assert probe.returncode == 0, probe.stderr
    path, ok = probe.stdout.split()
    assert Path(path).is_relative_to(site) and ok == "True"


def test_gt_twin_is_on_path_after_sourcing_the_workspace(colcon_install: Path) -> None:
    """`source install/setup.bash` puts `gt-twin` on PATH (and `ros2 run`'s lib/gt_twin has it)."""
    if shutil.which("bash") is None:
        require_path(Path("/bin/bash"), "bash (to source setup.bash)")
    prefix = colcon_install / "gt_twin"
    # what `ros2 run gt_twin gt-twin` runs:
    assert os.access(prefix / "lib/gt_twin/gt-twin", os.X_OK)
    clean_path = os.pathsep.join(p for p in os.environ["PATH"].split(os.pathsep)
                                 if not (Path(p) / "gt-twin").exists())
    env = {**os.environ, "PATH": clean_path}
    env.pop("PYTHONPATH", None)  # the workspace's setup.bash provides it
    script = (f"source {colcon_install}/setup.bash && command -v gt-twin && "
              "gt-twin --help")
    run = subprocess.run(["bash", "-c", script], env=env, capture_output=True, text=True,
                         timeout=120, cwd=colcon_install)
    assert run.returncode == 0, run.stdout + run.stderr
    where, _, usage = run.stdout.partition("\n")
    assert Path(where) == prefix / "bin/gt-twin"
    assert "usage: gt-twin" in usage and "steady" in usage


@pytest.mark.parametrize(("argv", "wrapper"), [
    (["setup.py", "egg_info", "build", "install", "--prefix", "/x"], True),  # colcon
    (["setup.py", "develop", "--prefix", "/x"], True),  # colcon --symlink-install
    (["setup.py", "bdist_wheel"], False),  # pip install .
    (["setup.py", "editable_wheel"], False),  # pip install -e .
])
def test_path_wrapper_only_in_colcon_installs(monkeypatch: pytest.MonkeyPatch,
                                              argv: list[str], wrapper: bool) -> None:
    """pip puts console scripts on PATH itself: a bin/gt-twin data file would clash there."""
    import setuptools

    captured: dict = {}
    monkeypatch.setattr(setuptools, "setup", lambda **kw: captured.update(kw))
    monkeypatch.setattr(sys, "argv", argv)
    monkeypatch.chdir(REPO)
    exec(compile((REPO / "setup.py").read_text(), "setup.py", "exec"), {"__name__": "setup"})
    dests = {dest: files for dest, files in captured["data_files"]}
    assert ("bin" in dests) == wrapper
    if wrapper:
        assert dests["bin"] == ["scripts/gt-twin"]
    assert "recorder_node = gt_twin.nodes.recorder_node:main" in \
        captured["entry_points"]["console_scripts"]


def test_colcon_build_prefills_the_numba_cache_of_the_install(colcon_install: Path) -> None:
    """Cold start: the build compiled the kernels into the installed package's cache, and
    every kernel the nodes start with loads from there (a second warm-up compiles none)."""
    site = next((colcon_install / "gt_twin/lib").glob("python3*/site-packages"))
    caches = list((site / "gt_twin/model/__pycache__").glob("numba-*"))
    assert len(caches) == 1, caches  # one cache, keyed on the installed model sources
    assert sum(1 for _ in caches[0].rglob("*.nbc")) > 50
    env = {**_env_without_numba_cache_dir(), "PYTHONPATH": str(site),
           "AMENT_PREFIX_PATH": str(colcon_install / "gt_twin")}  # as setup.bash sets it
    again = subprocess.run([sys.executable, "-m", "gt_twin.cli", "warmup", "--json"],
                           env=env, capture_output=True, text=True, timeout=600,
                           cwd=colcon_install)
    assert again.returncode == 0, again.stderr
    out = json.loads(again.stdout)
    assert Path(out["cache_dir"]) == caches[0]
    assert out["compiled"] == 0 and out["kernel_files"] == out["kernel_files_before"], out
