import pytest

# Imports inside the fixtures: the vcan tests run in a software-emulated VM where every
# import costs seconds, and they need none of the design tooling.


@pytest.fixture(scope="session")
def cfg():
    from codegen import config

    return config.load()


@pytest.fixture(scope="session")
def cal_design(cfg):
    from codegen.design import design

    return design(cfg.robot_set("calibrated"))


@pytest.fixture(scope="session")
def printed_design(cfg):
    from codegen.design import design

    return design(cfg)
