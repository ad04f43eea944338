"""ament_python / pip setup for gt_twin.

The ROS 2 client libraries are *not* in ``install_requires``: on a real Jazzy system they
come from the distribution, on a plain machine from ``requirements-ros.txt`` (PyPI wheels).
"""

import sys
from glob import glob

from setuptools import find_packages, setup

PACKAGE = "gt_twin"

# colcon (ament_python) runs `setup.py install`/`develop` and installs the console scripts into
# <prefix>/lib/gt_twin (setup.cfg); the wrapper in <prefix>/bin puts `gt-twin` on PATH there.
# pip builds wheels instead (console scripts already land on PATH), so it gets no wrapper.
_COLCON = bool({"install", "develop"} & set(sys.argv[1:]))

setup(
    name=PACKAGE,
    version="0.1.0",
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
    entry_points={
        "console_scripts": [
            "gt-twin = gt_twin.cli:main",
            "twin_node = gt_twin.nodes.twin_node:main",
            "calibrator_node = gt_twin.nodes.calibrator_node:main",
            "recorder_node = gt_twin.nodes.recorder_node:main",
        ],
    },
)
