"""ament_python package rcbht_monitor (pip-installable off ROS; colcon on a ROS machine)."""

from glob import glob

from setuptools import setup

PACKAGE = "rcbht_monitor"

setup(
    name=PACKAGE,
    version="0.1.0",
    description="RCBHT force/torque failure monitor for cantilever-snap assembly (ROS 2)",
    packages=[PACKAGE, f"{PACKAGE}.taxonomy", f"{PACKAGE}.nodes", f"{PACKAGE}._config"],
    package_dir={f"{PACKAGE}._config": "config"},
    package_data={f"{PACKAGE}._config": ["*.yaml"], PACKAGE: ["data/*.joblib"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*.yaml")),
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
                "ros-jazzy-rosgraph-msgs==2.0.3"],
        "test": ["pytest>=7", "hypothesis>=6", "ruff>=0.4", "pytest-timeout>=2"],
    },
    zip_safe=True,
    maintainer="rcbht_monitor developers",
    maintainer_email="dev@rcbht.invalid",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "rcbht = rcbht_monitor.cli:main",
            "wrench_player = rcbht_monitor.nodes.wrench_player:main",
            "primitive_segmenter = rcbht_monitor.nodes.primitive_segmenter:main",
            "behavior_composer = rcbht_monitor.nodes.behavior_composer:main",
            "anytime_composer = rcbht_monitor.nodes.behavior_composer:anytime_main",
            "failure_monitor = rcbht_monitor.nodes.failure_monitor:main",
            "rcbht_all_in_one = rcbht_monitor.nodes.all_in_one:main",
            "rcbht_container = rcbht_monitor.nodes.all_in_one:container_main",
        ],
    },
)
