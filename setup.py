"""ament_python package rcbht_monitor (pip-installable off ROS; colcon on a ROS machine)."""

import json
import os
import runpy
from glob import glob
from pathlib import Path

from setuptools import find_packages, setup

PACKAGE = "rcbht_monitor"
TAXONOMY = Path(__file__).parent / PACKAGE / "taxonomy"


def compiled_layers() -> list:
    """The taxonomy's rule layers compiled by mypyc, where it is installed (pip's build
    environment has it: pyproject.toml); pure Python without it or with RCBHT_COMPILE=0.
    Records the sources they were built from (see rcbht_monitor/taxonomy/compiled.py)."""
    info = runpy.run_path(str(TAXONOMY / "compiled.py"))
    (TAXONOMY / info["BUILT_FROM"]).unlink(missing_ok=True)
    if os.environ.get("RCBHT_COMPILE", "1") == "0":
        return []
    try:
        from mypyc.build import mypycify
    except ImportError:
        return []
    flags = ["--ignore-missing-imports", "--follow-imports=silent"]
    files = [f"{PACKAGE}/taxonomy/{m}.py" for m in info["COMPILED"]]
    try:
        ext = mypycify(flags + files, opt_level="3")
    except (Exception, SystemExit) as e:  # a mypy that rejects the code: stay pure Python
        print(f"rcbht_monitor: not compiled ({e!r}); the taxonomy runs as pure Python")
        return []
    digests = info["source_digests"](TAXONOMY)
    (TAXONOMY / info["BUILT_FROM"]).write_text(json.dumps(digests, indent=1) + "\n")
    return ext


setup(
    name=PACKAGE,
    version="0.1.0",
    description="RCBHT force/torque failure monitor for cantilever-snap assembly (ROS 2)",
    # every subpackage (a non-editable install, e.g. colcon build, gets only those listed)
    packages=[*find_packages(include=[PACKAGE, f"{PACKAGE}.*"]), f"{PACKAGE}._config"],
    package_dir={f"{PACKAGE}._config": "config"},
    package_data={f"{PACKAGE}._config": ["*.yaml", "tasks/*.yaml"], PACKAGE: ["data/*.npz"],
                  f"{PACKAGE}.taxonomy": ["_built_from.json"]},
    ext_modules=compiled_layers(),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*.yaml")),
        (f"share/{PACKAGE}/config/tasks", glob("config/tasks/*.yaml")),
        (f"share/{PACKAGE}/launch", glob("launch/*.launch.py")),
    ],
    python_requires=">=3.10",
    # setuptools only: on a ROS machine rosdep/apt provide the rest (package.xml); off ROS use
    # the extras below (pip install .[core,ros,test]).
    install_requires=["setuptools"],
    extras_require={
        # numpy / scipy / scikit-learn / joblib pinned: the shipped model bundle is a pickle
        "core": ["numpy==2.4.6", "scipy==1.17.1", "scikit-learn==1.9.1", "joblib==1.6.0",
                 "pyyaml>=6", "matplotlib>=3.7", "tqdm>=4.60", "rosbags>=0.9"],
        "ros": ["ros-jazzy-rclpy[fastrtps]==7.1.6", "ros-jazzy-geometry-msgs==5.3.6",
                "ros-jazzy-std-msgs==5.3.6", "ros-jazzy-diagnostic-msgs==5.3.6",
                "ros-jazzy-rosgraph-msgs==2.0.3",
                # managed nodes (rclpy.lifecycle; rclpy pulls them in, pinned here)
                "ros-jazzy-rcl-lifecycle==9.2.8", "ros-jazzy-lifecycle-msgs==2.0.3"],
        # mcap + mcap-ros2-support: an independent reader of the bags the tests write
        "test": ["pytest>=7", "hypothesis>=6", "ruff>=0.4", "pytest-timeout>=2", "mcap>=1.1",
                 "mcap-ros2-support>=0.5"],
    },
    zip_safe=False,
    maintainer="rcbht_monitor developers",
    maintainer_email="dev@rcbht.invalid",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "rcbht = rcbht_monitor.cli:main",
            "wrench_player = rcbht_monitor.nodes.wrench_player:main",
            "trial_recorder = rcbht_monitor.nodes.trial_recorder:main",
            "primitive_segmenter = rcbht_monitor.nodes.primitive_segmenter:main",
            "behavior_composer = rcbht_monitor.nodes.behavior_composer:main",
            "anytime_composer = rcbht_monitor.nodes.behavior_composer:anytime_main",
            "failure_monitor = rcbht_monitor.nodes.failure_monitor:main",
            "rcbht_all_in_one = rcbht_monitor.nodes.all_in_one:main",
            "rcbht_container = rcbht_monitor.nodes.all_in_one:container_main",
        ],
    },
)
