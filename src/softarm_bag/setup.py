from setuptools import find_packages, setup

package_name = "softarm_bag"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("lib/" + package_name, ["scripts/recorder"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="softarm developers",
    maintainer_email="softarm@example.com",
    description="softarm rosbag2 MCAP bags: writer, reader, recovery, info, recorder, playback.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "bag_recover = softarm_bag.recover:main",
        ],
    },
)
