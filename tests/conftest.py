import pytest

from codegen import config
from codegen.design import design


@pytest.fixture(scope="session")
def cfg():
    return config.load()


@pytest.fixture(scope="session")
def cal_design(cfg):
    return design(cfg.robot_set("calibrated"))


@pytest.fixture(scope="session")
def printed_design(cfg):
    return design(cfg)
