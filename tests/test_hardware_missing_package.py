"""Without a vendor library, --driver hardware says which package is missing and how to install it."""
import sys
import types

import pytest

from drivers import hardware
from drivers.hardware import HardwareUnavailable, make_hardware_cell, require
from tests.test_hardware_fakes import EXAMPLE_CELL


@pytest.mark.parametrize("module, package", hardware.VENDOR_PACKAGES)
def test_missing_library_names_its_package_and_the_install_command(monkeypatch, module, package):
    monkeypatch.setitem(sys.modules, module, None)  # makes `import module` raise ImportError
    with pytest.raises(HardwareUnavailable) as e:
        require(module)
    assert f"'{package}'" in str(e.value) and "pip install -e .[hardware]" in str(e.value)


@pytest.mark.parametrize("module, package", hardware.VENDOR_PACKAGES)
def test_make_hardware_cell_checks_every_library_before_opening_any_device(monkeypatch, module, package):
    def no_device(*args, **kwargs):
        raise AssertionError("no device may be opened while a library is missing")

    for name in ("open_arm_and_gripper", "open_tactile", "open_camera"):
        monkeypatch.setattr(hardware, name, no_device)
    for other, _ in hardware.VENDOR_PACKAGES:  # the others importable, installed here or not
        monkeypatch.setitem(sys.modules, other, types.ModuleType(other))
    monkeypatch.setitem(sys.modules, module, None)
    with pytest.raises(HardwareUnavailable, match=package):
        make_hardware_cell(EXAMPLE_CELL)


def test_hardware_unavailable_is_an_import_error():
    assert issubclass(HardwareUnavailable, ImportError)
