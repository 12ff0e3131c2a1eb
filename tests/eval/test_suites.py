import os

import pytest

from pairgs_ros.errors import PairGSError
from pairgs_ros.eval.suites import SUITES, suite_scenes


def test_a_generated_suite_is_reused(ci_scene, minilm):
    stamp = os.path.getmtime(os.path.join(ci_scene, "queries.json"))
    again = suite_scenes("ci", os.path.dirname(ci_scene), minilm)
    assert again == [ci_scene] and os.path.getmtime(os.path.join(ci_scene, "queries.json")) == stamp


def test_dev_and_fresh_seeds_are_kept_apart():
    assert not set(SUITES["dev"]["seeds"]) & set(SUITES["fresh"]["seeds"])


def test_an_unknown_suite_names_the_known_ones(tmp_path, minilm):
    with pytest.raises(PairGSError, match="unknown suite 'huge'; choose one of ci, regression, dev, fresh"):
        suite_scenes("huge", str(tmp_path), minilm)
