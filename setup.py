"""ament_python package quad_smc: builds with colcon on ROS 2 Jazzy and with pip in a venv."""
import ast
from glob import glob
import os

from setuptools import find_packages, setup

PACKAGE = "quad_smc"
HERE = os.path.dirname(os.path.abspath(__file__))


def node_executables():
    """The node executables of quad_smc/stack/names.py (NODES, CONTAINER), read as text: nothing is imported."""
    names = {}
    for node in ast.parse(open(os.path.join(HERE, "quad_smc", "stack", "names.py")).read()).body:
        name = getattr(node.targets[0], "id", None) if isinstance(node, ast.Assign) else None
        if name in ("NODES", "CONTAINER"):
            names[name] = ast.literal_eval(node.value)
    return [f"{name} = quad_smc.nodes.{name}:main" for name in names["NODES"]] + \
        [f"{names['CONTAINER']} = quad_smc.nodes.container:main"]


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
            *node_executables(),
        ],
    },
)
