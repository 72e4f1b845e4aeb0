"""ament_python package grasp_fce_evaluator."""

from glob import glob

from setuptools import find_packages, setup

package_name = "grasp_fce_evaluator"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", sorted(glob("config/*"))),  # its own files (links into config/)
    ],
    install_requires=["setuptools"],
    extras_require={"test": ["pytest"]},  # colcon test runs pytest (not unittest) for this package
    zip_safe=True,
    maintainer="grasp-fce maintainers",
    maintainer_email="maintainers@grasp-fce.example.org",
    description=(
        "Hierarchical fuzzy comprehensive evaluation (improved FCE, relative factor set) "
        "and the existing-FCE baseline, ranking grasp targets."
    ),
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "evaluator_node = grasp_fce_evaluator.evaluator_node:main",
            "fce_evaluate = grasp_fce_evaluator.cli:main",
            "fce_calibrate = grasp_fce_evaluator.calibration_cli:main",
        ],
    },
)
