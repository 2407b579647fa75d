from glob import glob

from setuptools import find_packages, setup

package_name = "par4_runtime"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={package_name: ["config/*.xml"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", glob(package_name + "/config/*")),
        ("share/" + package_name + "/launch", glob("launch/*.py")),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="Par4 maintainers",
    maintainer_email="par4-maintainers@example.org",
    description="Par4 ROS runtime the nodes share: start-up and signals, spinner, parameters, messages, processes.",
    license="Apache-2.0",
    entry_points={"console_scripts": []},
)
