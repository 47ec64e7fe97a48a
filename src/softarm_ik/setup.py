from glob import glob

from setuptools import find_packages, setup

package_name = "softarm_ik"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", glob("config/*")),
        ("share/" + package_name + "/launch", glob("launch/*")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="softarm developers",
    maintainer_email="softarm@example.com",
    description="softarm datasets, dual LSTM models, runtime and inverse controller.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "ik_controller = softarm_ik.ik_controller:main",
            "softarm_train = softarm_ik.train:main",
            "softarm_evaluate = softarm_ik.evaluate:main",
            "softarm_ablation = softarm_ik.ablation:main",
            "softarm_dataset = softarm_ik.dataset:main",
        ],
    },
)
