from glob import glob

from setuptools import setup

package_name = "sugarl_ros"

setup(
    name=package_name,
    version="0.1.0",
    packages=[package_name, f"{package_name}.core", f"{package_name}.core.agents", f"{package_name}.core.backends",
              f"{package_name}.ros", f"{package_name}.nodes", f"{package_name}.tools", "sim_bridge", "sim_bridge.backends"],
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{package_name}"]),
        (f"share/{package_name}", ["package.xml"]),
        (f"share/{package_name}/config", sorted(glob("config/*.yaml"))),     # every node's generated parameters
        (f"share/{package_name}/configs", sorted(glob("configs/*.yaml"))),   # every launch config
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="sugarl_ros maintainers",
    maintainer_email="maintainers@sugarl-ros.dev",
    description="SUGARL active-vision reinforcement learning on ROS 2 with a Robosuite movable camera",
    license="MIT",
    entry_points={
        "console_scripts": [
            "sim_bridge = sim_bridge.node:main",
            "pvm_node = sugarl_ros.nodes.pvm_node:main",
            "policy_node = sugarl_ros.nodes.policy_node:main",
            "recorder = sugarl_ros.nodes.recorder:main",
            "trainer = sugarl_ros.nodes.trainer:main",
            "camera_adapter = sugarl_ros.nodes.camera_adapter:main",
            "command_output = sugarl_ros.nodes.command_output:main",
            "sugarl-teleop = sugarl_ros.tools.teleop:main",
            "sugarl-launch = sugarl_ros.tools.launch:main",
            "sugarl-eval = sugarl_ros.tools.evaluate:main",
            "sugarl-experiment = sugarl_ros.tools.experiment:main",
            "sugarl-bag = sugarl_ros.tools.bag:main",
            "sugarl-topic = sugarl_ros.tools.topic:main",
            "sugarl-export = sugarl_ros.tools.export:main",
            "sugarl-atari = sugarl_ros.tools.atari:main",
            "sugarl-sweep = sugarl_ros.tools.sweep:main",
        ],
    },
)
