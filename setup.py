from glob import glob

from setuptools import find_packages, setup

package_name = "terrain_deform"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(include=[package_name, f"{package_name}.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{package_name}"]),
        (f"share/{package_name}", ["package.xml"]),
        (f"share/{package_name}/config", glob("config/*.yaml")),
    ],
    install_requires=["setuptools"],
    extras_require={"mujoco": ["mujoco>=3.1"], "dem": ["rasterio>=1.3"], "world": ["zarr>=3"]},
    zip_safe=False,
    maintainer="terrain_deform maintainers",
    maintainer_email="maintainers@terrain-deform.dev",
    description="Physically based real-time deformable terrain for ROS 2",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [
            f"terrain_node = {package_name}.ros.node:main",
            f"terrain_lifecycle_node = {package_name}.ros.lifecycle_node:main",
            f"terrain_demo = {package_name}.apps.demo:main",
            f"terrain_rover_demo = {package_name}.apps.rover_demo:main",
        ],
    },
)
