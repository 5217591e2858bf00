"""Shared pytest configuration."""

# --- Hardware options (drivers: CPX400DP supply, NI cDAQ load cell) --------------
# Tests marked ``hardware`` run only when an option names the device.  If you need
# more pytest_addoption / collection hooks, extend these functions rather than
# defining them again below (a second definition silently replaces the first).
import pytest as _pytest_hw


def pytest_addoption(parser):
    group = parser.getgroup("hardware", "tests against the real rig (skipped by default)")
    group.addoption(
        "--hardware-supply",
        default=None,
        metavar="RESOURCE",
        help="VISA resource of a CPX400DP, e.g. ASRL/dev/ttyACM0::INSTR or TCPIP0::192.168.1.50::9221::SOCKET",
    )
    group.addoption(
        "--hardware-daq", default=None, metavar="DEVICE", help="NI-9223 module name in NI MAX, e.g. cDAQ1Mod1"
    )


def pytest_collection_modifyitems(config, items):
    supply = config.getoption("--hardware-supply")
    daq = config.getoption("--hardware-daq")
    for item in items:
        if "hardware" not in item.keywords:
            continue
        needs_supply = "hardware_supply" in getattr(item, "fixturenames", ())
        needs_daq = "hardware_daq" in getattr(item, "fixturenames", ())
        if (needs_supply and not supply) or (needs_daq and not daq) or not (supply or daq):
            item.add_marker(
                _pytest_hw.mark.skip(
                    reason="hardware test: give --hardware-supply RESOURCE and/or --hardware-daq DEVICE"
                )
            )


@_pytest_hw.fixture
def hardware_supply(request):
    """The VISA resource given with --hardware-supply."""
    value = request.config.getoption("--hardware-supply")
    if not value:
        _pytest_hw.skip("no --hardware-supply RESOURCE given")
    return value


@_pytest_hw.fixture
def hardware_daq(request):
    """The NI device given with --hardware-daq."""
    value = request.config.getoption("--hardware-daq")
    if not value:
        _pytest_hw.skip("no --hardware-daq DEVICE given")
    return value
