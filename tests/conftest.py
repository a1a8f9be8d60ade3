import pytest

# Imports inside the fixtures: the vcan tests run in a software-emulated VM where every
# import costs seconds, and they need none of the design tooling.


@pytest.fixture(scope="session")
def cfg():
    from ddtrack.codegen import config

    return config.load()


@pytest.fixture(scope="session")
def cal_design(cfg):
    from ddtrack.codegen.design import design

    return design(cfg.robot_set("calibrated"))


@pytest.fixture(scope="session")
def printed_design(cfg):
    from ddtrack.codegen.design import design

    return design(cfg)


# ---- the C firmware (tests/test_c_*.py) ---------------------------------------------------------------

@pytest.fixture(scope="session")
def c_build_root(tmp_path_factory):
    return tmp_path_factory.mktemp("cbuild")


@pytest.fixture(scope="session")
def c_lib(cal_design, c_build_root):
    """The C firmware for the calibrated design, UBSan build, loaded with ctypes."""
    from ddtrack.codegen.cbuild import build as cbuild

    return cbuild.load(cal_design.firmware, "undefined", c_build_root)


@pytest.fixture(scope="session")
def py(cal_design):
    """The Python fixed-point firmware behind the vector-replay interface."""
    from ddtrack.codegen.cbuild.bindings import PyBackend

    return PyBackend(cal_design.firmware)


@pytest.fixture(scope="session")
def cb(c_lib):
    """The C firmware behind the same interface."""
    from ddtrack.codegen.cbuild.bindings import CBackend

    return CBackend(c_lib)
