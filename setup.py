"""Maps the top-level folders onto the ``truebox`` namespace.

``generator/``, ``schemas/`` and ``loaders/`` become ``truebox.generator``,
``truebox.schemas`` and ``truebox.loaders`` (editable installs included), so
the generic names are never claimed in site-packages. Everything else lives in
pyproject.toml.
"""

from setuptools import find_packages, setup

ROOTS = ("generator", "schemas", "loaders")

packages = []
package_dir = {}
for root in ROOTS:
    package_dir[f"truebox.{root}"] = root
    packages.append(f"truebox.{root}")
    packages += [f"truebox.{root}.{sub}" for sub in find_packages(root)]

setup(
    packages=packages,
    package_dir=package_dir,
    package_data={"truebox.schemas": ["*.json"], "truebox.generator": ["synth/assets/*", "evaluation/assets/*"]},
)
