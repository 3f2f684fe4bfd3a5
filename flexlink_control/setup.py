"""ament_python package flexlink_control: install layout as colcon and `ros2 run` expect it."""

from glob import glob

from setuptools import find_packages, setup

package_name = "flexlink_control"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*"]),
    data_files=[
        # ament index marker: makes the package visible to ros2 pkg / get_package_prefix()
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        # parameter files (config/*.yaml); add further globs (graphs, ...) here as they appear
        ("share/" + package_name + "/config", glob("config/*.yaml")),
        # node graphs for `flexlink launch NAME`
        ("share/" + package_name + "/graphs", glob("graphs/*.yaml")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="flexlink maintainers",
    maintainer_email="flexlink-maintainers@example.com",
    description="ROS 2 node package of the observer, controller and trajectory nodes.",
    license="Apache-2.0",
    entry_points={
        # node executables, installed to lib/flexlink_control/ (see setup.cfg) where ros2 run looks
        "console_scripts": [
            "eso = flexlink_control.eso_node:main",
            "controller = flexlink_control.controller_node:main",
            "trajectory = flexlink_control.trajectory_node:main",
        ],
        # the node classes, for containers (several nodes in one process: flexlink.ros.container)
        "flexlink.components": [
            "eso = flexlink_control.eso_node:EsoNode",
            "controller = flexlink_control.controller_node:ControllerNode",
            "trajectory = flexlink_control.trajectory_node:TrajectoryNode",
        ],
    },
)
