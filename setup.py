"""ament_python package quad_smc: builds with colcon on ROS 2 Jazzy and with pip in a venv."""
from glob import glob
import os

from setuptools import find_packages, setup

PACKAGE = "quad_smc"


def tree(folder):
    """data_files entries installing every file under folder to share/quad_smc/folder."""
    entries = {}
    for path in glob(os.path.join(folder, "**", "*"), recursive=True):
        if os.path.isfile(path):
            entries.setdefault(os.path.join("share", PACKAGE, os.path.dirname(path)), []).append(path)
    return sorted(entries.items())


setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(include=["quad_sim", "quad_sim.*", "quad_smc", "quad_smc.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE]),
        ("share/" + PACKAGE, ["package.xml"]),
        *tree("config"),
        *tree("launch"),
    ],
    install_requires=["setuptools"],
    # Sweeps and tuning on Dask, Parquet output (requirements-cluster.txt pins them); the core needs none.
    extras_require={"cluster": ["dask[distributed]>=2024.1", "cma>=3.3", "pyarrow>=14"]},
    zip_safe=True,
    maintainer="quad_smc developers",
    maintainer_email="quad-smc@example.com",
    description="Sliding-mode quadrotor flight stack with offset cancellation for nonidentical rotors",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [
            "quad-smc = quad_smc.cli:main",
            "simulator = quad_smc.nodes.simulator:main",
            "test_stand = quad_smc.nodes.test_stand:main",
            "attitude_controller = quad_smc.nodes.attitude_controller:main",
            "position_tracker = quad_smc.nodes.position_tracker:main",
            "param_identifier = quad_smc.nodes.param_identifier:main",
            "recorder = quad_smc.nodes.recorder:main",
            "player = quad_smc.nodes.player:main",
            "visualizer = quad_smc.nodes.visualizer:main",
            "stack = quad_smc.nodes.container:main",
        ],
    },
)
