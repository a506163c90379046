"""colcon / ament_python build of the ``vabh_ros`` package (``colcon build``).

The Python packages live at the top of the repository (``vabh_core``, the
``vabh`` command, ``vabh_ros`` itself = this folder); this file installs them
with the node executables in ``lib/vabh_ros`` (what ``ros2 run`` executes), the
launch file and params files in ``share/vabh_ros`` and the ament index marker.
Development installs use the repository's ``pyproject.toml`` instead.
"""

import tomllib
from glob import glob
from pathlib import Path

from setuptools import Extension, setup

PACKAGE = "vabh_ros"
NODES = ("plant_simulator", "vabh_controller", "excitation_generator", "bag_recorder", "vabh_rt",
         "vabh_monitor")


def _extensions() -> list[Extension]:
    """The hard loop's C extension, as the repository's pyproject.toml defines it."""
    root = Path(__file__).resolve().parent.parent  # absolute: "../" breaks the object paths
    doc = tomllib.loads((root / "pyproject.toml").read_text())
    out = []
    for e in doc["tool"]["setuptools"]["ext-modules"]:
        out.append(Extension(e["name"], sources=[str(root / s) for s in e["sources"]],
                             include_dirs=[str(root / d) for d in e.get("include-dirs", [])],
                             define_macros=[tuple(m) for m in e.get("define-macros", [])],
                             extra_compile_args=e.get("extra-compile-args", []),
                             libraries=e.get("libraries", [])))
    return out


setup(
    name=PACKAGE,
    version="0.1.0",
    packages=[PACKAGE, *(f"{PACKAGE}.{s}" for s in ("rig", "tools")), "vabh_core",
              *(f"vabh_core.{s}" for s in ("records", "model", "control", "signals", "rt",
                                          "workflows")), "vabh", "vabh.cli"],
    ext_modules=_extensions(),
    package_dir={PACKAGE: ".", "vabh_core": "../vabh_core", "vabh": "../vabh"},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/launch", glob("launch/*.launch.py")),
        (f"share/{PACKAGE}/params", glob("../params/*.yaml")),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="vabh developers",
    maintainer_email="dev@vabh.invalid",
    description="Virtual acoustic black hole: synthesis library and ROS 2 nodes",
    license="MIT",
    entry_points={"console_scripts": [
        *(f"{n} = {PACKAGE}.{n}:main" for n in NODES),
        "vabh = vabh.cli:main",
    ]},
)
