"""Each package installs only its own configuration files; config/ stays the one place users edit."""

from __future__ import annotations

import os
from pathlib import Path

from grasp_fce_common.parameter_file import CONFIG_OWNERS, find_config

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("grasp_fce_common", "grasp_fce_evaluator", "grasp_fce_perception", "grasp_fce_robot_sim")


def test_every_config_file_has_one_owner_that_links_it():
    shipped = sorted(p.name for p in (ROOT / "config").iterdir() if p.is_file())
    assert sorted(n for n in CONFIG_OWNERS if (ROOT / "config" / n).exists()) == shipped
    for package in PACKAGES:
        folder = ROOT / "src" / package / "config"
        own = sorted(n for n, owner in CONFIG_OWNERS.items() if owner == package and (ROOT / "config" / n).exists())
        links = sorted(p.name for p in folder.iterdir()) if folder.is_dir() else []
        assert links == own, package
        for name in links:
            link = folder / name
            assert link.is_symlink() and link.resolve() == (ROOT / "config" / name).resolve(), link


def test_the_installed_share_holds_the_packages_own_files():
    # (setup.py installs config/* of the package, which the test above pins to its own links; a
    # developer's install/ may still hold files of an older layout, so this checks inclusion.)
    from ament_index_python.packages import get_package_share_directory

    for package in PACKAGES:
        share = Path(get_package_share_directory(package)) / "config"
        own = sorted(n for n, owner in CONFIG_OWNERS.items() if owner == package and (ROOT / "config" / n).exists())
        assert set(own) <= {p.name for p in share.iterdir()}, package


def test_find_config_falls_back_to_the_owners_share(monkeypatch, tmp_path):
    monkeypatch.setenv("GRASP_FCE_ROOT", str(tmp_path))  # a checkout without the file
    found = find_config("camera.yaml")
    assert found is not None and found.name == "camera.yaml"
    assert os.path.samefile(found, ROOT / "config" / "camera.yaml")
