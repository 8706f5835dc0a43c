"""ament_python package of the bowsim ROS 2 nodes."""

from glob import glob

from setuptools import find_packages, setup

package_name = "bowsim_nodes"

# executable name -> module:function (ros2 run bowsim_nodes <executable>)
EXECUTABLES = {
    "recorder": "bowsim_nodes.recorder_node:main",
    "replay": "bowsim_nodes.replay_node:main",
    "rerun_bridge": "bowsim_nodes.rerun_bridge_node:main",
    "simulator": "bowsim_nodes.simulator_node:main",
    "gesture": "bowsim_nodes.gesture_node:main",
    "classifier": "bowsim_nodes.classifier_node:main",
    "bringup": "bowsim_nodes.bringup:main",
}

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/launch", glob("launch/*.launch.py")),
        ("share/" + package_name + "/config", glob("config/*.yaml") + glob("config/*.csv")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="bowsim developers",
    maintainer_email="bowsim@example.org",
    description="ROS 2 nodes of the bowsim bowed-string simulator",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [f"{name} = {target}" for name, target in EXECUTABLES.items()],
    },
)
