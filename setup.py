"""Package discovery for the mapped source folders (see pyproject.toml for everything else)."""

from setuptools import find_namespace_packages, setup

# Source folder -> installed package. drivers/, fusion/ and modelers/ sit at the repository top level
# (the product's layout) but install as headrig.drivers etc., so no generic top-level names land in
# site-packages.
ROOTS = {
    "headrig": "headrig",
    "headrig.drivers": "drivers",
    "headrig.fusion": "fusion",
    "headrig.modelers": "modelers",
}

packages: list[str] = []
package_dir: dict[str, str] = {}
for name, folder in ROOTS.items():
    package_dir[name] = folder
    packages.append(name)
    # namespace discovery so data folders (headrig/data, scenes) install too, as package data
    for sub in find_namespace_packages(folder, exclude=["*__pycache__*"]):
        packages.append(f"{name}.{sub}")
        package_dir[f"{name}.{sub}"] = f"{folder}/{sub.replace('.', '/')}"

setup(
    packages=packages,
    package_dir=package_dir,
    package_data={"headrig": ["data/*", "data/**/*", "py.typed"]},
)
