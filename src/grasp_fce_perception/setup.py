"""ament_python package grasp_fce_perception."""

from glob import glob

from setuptools import find_packages, setup

package_name = "grasp_fce_perception"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    # the learned segmentation's net (learned_regions.py; trained by scripts/region_net/train.py)
    package_data={package_name: ["models/*.onnx"]},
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
        "Stereo perception of stacked fruit clusters: per-cluster grasp factors from left/right images with OpenCV."
    ),
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "perception_node = grasp_fce_perception.perception_node:main",
            "stereo_calibrate = grasp_fce_perception.stereo_calibrate:main",
        ],
    },
)
