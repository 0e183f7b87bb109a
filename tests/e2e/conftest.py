"""The end-to-end tests start whole systems of processes (six for one `srrl up`): they run one
at a time, on one pytest-xdist worker (the group "e2e"), while the other workers take the unit
and integration tests — two systems at once on two cores would time each other out."""

import pytest


def pytest_collection_modifyitems(items):
    for item in items:
        if "/tests/e2e/" in str(item.fspath):
            item.add_marker(pytest.mark.xdist_group("e2e"))
