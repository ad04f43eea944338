"""ament_python / pip setup for gt_twin.

The ROS 2 client libraries are *not* in ``install_requires``: on a real Jazzy system they
come from the distribution, on a plain machine from ``requirements-ros.txt`` (PyPI wheels).
"""

import os
import subprocess
import sys
from glob import glob

from setuptools import find_packages, setup
from setuptools.command.develop import develop
from setuptools.command.install import install

PACKAGE = "gt_twin"

# colcon (ament_python) runs `setup.py install`/`develop` and installs the console scripts into
# <prefix>/lib/gt_twin (setup.cfg); the wrapper in <prefix>/bin puts `gt-twin` on PATH there.
# pip builds wheels instead (console scripts already land on PATH), so it gets no wrapper.
_COLCON = bool({"install", "develop"} & set(sys.argv[1:]))


def _warm_up(site: str, prefix: str = "") -> None:
    """Pre-fill numba's kernel cache of the package installed in ``site`` (`gt-twin warmup`,
    ~1-2 min of compilation once), so the nodes' first start takes seconds, not ~30-60 s.
    GT_TWIN_SKIP_WARMUP=1 skips it; a failure only warns (the first start then compiles).
    ``prefix``: the install prefix, put on AMENT_PREFIX_PATH to find share/gt_twin/config."""
    if os.environ.get("GT_TWIN_SKIP_WARMUP", "").strip() not in ("", "0"):
        print("gt_twin: GT_TWIN_SKIP_WARMUP set: numba cache not pre-filled")
        return
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        p for p in (site, os.environ.get("PYTHONPATH", "")) if p)}
    if prefix:
        env["AMENT_PREFIX_PATH"] = os.pathsep.join(
            p for p in (prefix, os.environ.get("AMENT_PREFIX_PATH", "")) if p)
    print(f"gt_twin: gt-twin warmup (compiling the model kernels into {site})", flush=True)
    # cwd = site: `python -m` puts the cwd first on sys.path (colcon runs setup.py in the
    # source tree, whose gt_twin would shadow the installed copy and its cache)
    rc = subprocess.call([sys.executable, "-m", "gt_twin.cli", "warmup"], env=env, cwd=site)
    if rc:
        print(f"gt_twin: warning: gt-twin warmup failed (rc {rc}); the first node start "
              "compiles the kernels")


class _InstallWithWarmup(install):
    """colcon's `setup.py install`, then the warm-up of the installed copy."""

    def run(self) -> None:
        super().run()
        _warm_up(os.path.abspath(self.install_lib), os.path.abspath(self.install_data))


class _DevelopWithWarmup(develop):
    """colcon --symlink-install's `setup.py develop`, then the warm-up of the source tree."""

    def run(self) -> None:
        super().run()
        if not self.uninstall:
            _warm_up(os.path.dirname(os.path.abspath(__file__)))

setup(
    name=PACKAGE,
    version="0.3.0",
    packages=find_packages(exclude=["test", "test.*", "bench", "bench.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE]),
        ("share/" + PACKAGE, ["package.xml"]),
        ("share/" + PACKAGE + "/config", glob("config/*.yaml")),
        ("share/" + PACKAGE + "/launch", glob("launch/*.launch.py")),
        ("share/" + PACKAGE, ["LICENSE"]),
        ("share/" + PACKAGE + "/rosdep", ["rosdep/gt_twin.yaml"]),
    ]
    + ([("bin", ["scripts/gt-twin"])] if _COLCON else []),
    python_requires=">=3.10",
    install_requires=[
        "numpy>=1.24",
        "scipy>=1.10",
        "numba>=0.58",
        "pyyaml>=6",
        "matplotlib>=3.6",
        "mcap>=1.1",
        "mcap-ros2-support>=0.5",
        "tqdm>=4.60",
        "zstandard>=0.21",
        "rosbags>=0.10",
        "dask[distributed]>=2023.1",  # gap-benchmark --plant variant: cases as Dask tasks
        "cryptography>=42",  # Ed25519 signatures of calibration records (docs/security.md)
    ],
    zip_safe=True,
    maintainer="gt_twin developers",
    maintainer_email="gt-twin@example.invalid",
    description="Digital twin of a GE PG9171E heavy-duty gas turbine (CMF/ICV, MIDBO, ROS 2).",
    license="Apache-2.0",
    cmdclass=({"install": _InstallWithWarmup, "develop": _DevelopWithWarmup} if _COLCON
              else {}),
    entry_points={
        "console_scripts": [
            "gt-twin = gt_twin.cli:main",
            "twin_node = gt_twin.nodes.twin_node:main",
            "calibrator_node = gt_twin.nodes.calibrator_node:main",
            "recorder_node = gt_twin.nodes.recorder_node:main",
            "twin_fleet = gt_twin.nodes.fleet:main",
        ],
    },
)
