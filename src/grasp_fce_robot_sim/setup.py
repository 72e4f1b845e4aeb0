"""ament_python package grasp_fce_robot_sim."""

from glob import glob

from setuptools import find_packages, setup

package_name = "grasp_fce_robot_sim"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", sorted(glob("config/*"))),  # its own files (links into config/)
        ("share/" + package_name + "/launch", sorted(glob("launch/*.launch.py"))),
        ("share/" + package_name + "/rviz", sorted(glob("rviz/*"))),
    ],
    install_requires=["setuptools"],
    extras_require={"test": ["pytest"]},  # colcon test runs pytest (not unittest) for this package
    zip_safe=True,
    maintainer="grasp-fce maintainers",
    maintainer_email="maintainers@grasp-fce.example.org",
    description=(
        "Simulated 4-R(2-SS) parallel robot, conveyor sorting cycle, simulated world of stacked "
        "clusters with stereo rendering, rosbag2 record and replay."
    ),
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "robot_sim_node = grasp_fce_robot_sim.robot_sim_node:main",
            "record_scenes = grasp_fce_robot_sim.record_scenes:main",
            "bag_play = grasp_fce_robot_sim.bags.bag_play:main",
            "bag_recover = grasp_fce_robot_sim.bags.bag_recover:main",
            "preview_images = grasp_fce_robot_sim.preview_images:main",
        ],
    },
)
