from glob import glob

from setuptools import find_packages, setup

package_name = "softarm_mocap"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", glob("config/*")),
        ("share/" + package_name + "/launch", glob("launch/*")),
        ("lib/" + package_name, ["scripts/mocap_node"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="softarm developers",
    maintainer_email="softarm@example.com",
    description="softarm NOKOV motion capture over VRPN.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "trc_to_bag = softarm_mocap.trc:main",
        ],
    },
)
