"""ament_python package flexlink_hw: install layout as colcon and `ros2 run` expect it."""

from glob import glob

from setuptools import find_packages, setup

package_name = "flexlink_hw"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*"]),
    data_files=[
        # ament index marker: makes the package visible to ros2 pkg / get_package_prefix()
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        # parameter files (config/*.yaml)
        ("share/" + package_name + "/config", glob("config/*.yaml")),
        # node graphs for `flexlink launch NAME`
        ("share/" + package_name + "/graphs", glob("graphs/*.yaml")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="flexlink maintainers",
    maintainer_email="flexlink-maintainers@example.com",
    description="ROS 2 node package of the hardware bridge and board backends.",
    license="Apache-2.0",
    entry_points={
        # node executables, installed to lib/flexlink_hw/ (see setup.cfg) where ros2 run looks
        "console_scripts": ["hardware_bridge = flexlink_hw.bridge_node:main"],
        # the node class, for containers (several nodes in one process: flexlink.ros.container)
        "flexlink.components": ["hardware_bridge = flexlink_hw.bridge_node:BridgeNode"],
    },
)
