import pytest

from npfield_wb.footprint import WholeBodyRobot


@pytest.fixture(scope="session")
def robot() -> WholeBodyRobot:
    return WholeBodyRobot()
