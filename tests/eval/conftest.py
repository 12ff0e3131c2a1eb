import pytest

from pairgs_ros.eval.suites import suite_scenes


@pytest.fixture(scope="session")
def ci_scene(tmp_path_factory, minilm):
    """The ``ci`` suite's one tiny scene, generated once per test session."""
    return suite_scenes("ci", str(tmp_path_factory.mktemp("suite")), minilm)[0]
