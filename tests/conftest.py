import pytest

from codegen import config


@pytest.fixture(scope="session")
def cfg():
    return config.load()


@pytest.fixture(scope="session")
def cal_design(cfg):
    from codegen.design import design  # imported when needed: python-control takes minutes to import in the VM

    return design(cfg.robot_set("calibrated"))


@pytest.fixture(scope="session")
def printed_design(cfg):
    from codegen.design import design

    return design(cfg)
