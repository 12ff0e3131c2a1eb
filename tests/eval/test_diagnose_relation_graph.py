"""scripts/diagnose-relation-graph: its measures on hand-made inputs, and a run on the ci scene."""

import importlib.machinery
import importlib.util
import os
import re

import numpy as np
import pytest

from pairgs_ros.cluster_tree import ClusterTree
from pairgs_ros.eval.benchmark import tree_oracle
from pairgs_ros.raster.conventions import INVISIBLE, NOISE

SCRIPT = os.path.join(os.path.dirname(__file__), "..", "..", "scripts", "diagnose-relation-graph")


@pytest.fixture(scope="module")
def script():
    loader = importlib.machinery.SourceFileLoader("diagnose_relation_graph", SCRIPT)
    module = importlib.util.module_from_spec(importlib.util.spec_from_loader(loader.name, loader))
    loader.exec_module(module)
    return module


def _tree(n, members):
    sizes = [len(m) for m in members]
    return ClusterTree(n, parent=np.full(len(members), -1), level=np.ones(len(members), np.int64),
                       threshold=np.zeros(len(members)), member_start=np.concatenate([[0], np.cumsum(sizes)]),
                       member_index=np.array([i for m in members for i in m], np.int64))


def test_weighted_oracle_counts_each_gaussian_by_its_weight(script):
    tree = _tree(6, [[0, 1, 2, 5], [3, 4]])
    truth = np.array([1, 1, 0, 0, 0, 0], bool)
    valid = np.array([1, 1, 1, 1, 1, 0], bool)
    # uniform weights give the counted IoU; Gaussian 5 (not valid) counts on neither side
    assert np.allclose(script.weighted_oracle(tree, truth, valid, np.ones(6)), tree_oracle(tree, truth, valid))
    weight = np.array([3.0, 1.0, 4.0, 1.0, 1.0, 9.0])
    # node 0: truth ω 4 all inside, the node's valid ω 8, union 8
    assert np.allclose(script.weighted_oracle(tree, truth, valid, weight), [0.5, 0.0])


def test_noise_causes_split_the_papers_noise_views(script):
    # one Gaussian, five views: invisible; no mask at centre nor peak; none at the centre, mask 2 at
    # the peak; masks 1 and 2; mask 1 at both
    m_center = np.array([[3, -1, -1, 1, 1]], np.int16)
    m_max = np.array([[3, -1, 2, 2, 1]], np.int16)
    codes = np.array([[INVISIBLE, NOISE, NOISE, NOISE, 1]], np.int16)
    assert script.noise_causes(codes, m_center, m_max, np.array([0])) == (0.75, 0.25, 0.25, 0.25)
    # codes that relabel the two-mask view keep its cause but not its NOISE
    codes[0, 3] = 1
    assert script.noise_causes(codes, m_center, m_max, np.array([0]))[0] == 0.5


def test_mask_owners_name_the_object_holding_most_of_each_mask(script):
    # view 0: mask 0 holds Gaussians 0, 1 (object 0, ω 1 + 1) and 2 (object 1, ω 3); mask 1 only
    # background (label −1). View 1: mask 0 holds Gaussian 2 alone; Gaussian 0 has no mask there.
    m_center = np.array([[0, -1], [0, 1], [0, 0], [1, 1]], np.int16)
    weight = np.array([[1.0, 2.0], [1.0, 1.0], [3.0, 1.0], [1.0, 0.0]], np.float32)
    labels = np.array([0, 0, 1, -1])
    owners = script.mask_owners(m_center, weight, labels)
    assert owners[0].tolist() == [1, -1]
    # mask 1 of view 1: Gaussian 1 (object 0) counts, Gaussian 3 does not (ω 0)
    assert owners[1].tolist() == [1, 0]


def test_view_cases_split_two_mask_views_by_the_peaks_owner(script):
    # one Gaussian of object 0 in four views (ω 4, 2, 1, 1): one mask at centre and peak; two masks
    # with the peak in another of object 0's masks; two masks with the peak in object 1's mask;
    # invisible (not counted)
    stats = type("Stats", (), {})()
    stats.m_center = np.array([[0, 0, 0, 0]], np.int16)
    stats.m_max = np.array([[0, 1, 2, 0]], np.int16)
    stats.m_iv = np.array([[0, NOISE, NOISE, INVISIBLE]], np.int16)
    stats.weight = np.array([[4.0, 2.0, 1.0, 1.0]], np.float32)
    owners = np.array([[0, 0, 1]] * 4)
    cases, relative = script.view_cases(stats, np.array([0]), owners, np.array([0]))
    assert cases["one mask at centre and peak"] == pytest.approx(4 / 7)
    assert cases["two masks, the peak's of its own object"] == pytest.approx(2 / 7)
    assert cases["two masks, the peak's of another or the background"] == pytest.approx(1 / 7)
    assert cases["none"] == 0
    assert relative == pytest.approx(np.median([2 / 4, 1 / 4]))


def test_runs_on_a_generated_scene_and_reports_each_method(script, ci_scene, capsys):
    assert script.main([ci_scene, "--methods", "pairgs,centre-index-only"]) == 0
    out = capsys.readouterr().out
    for method in ("pairgs", "centre-index-only"):
        assert re.search(rf"^{method}\n  NOISE share of visible views: object ", out, re.M)
    assert len(re.findall(r"best node's IoU per entity: mean 0\.\d{3}", out)) == 2
    assert len(re.findall(r"object Gaussians in no root: (none|0\.\d{3}, rendering)", out)) == 2
    # PairGS's lost Gaussians against the centre's codes, once
    assert re.search(r"^pairgs against centre-index-only\n  object Gaussians in no root here but in one with "
                     r"centre-index-only: (none|0\.\d{3}, rendering)", out, re.M)


def test_an_unknown_method_exits_2(script, capsys):
    assert script.main(["scene", "--methods", "no-completion"]) == 2
    assert "no ablation of the graph or the tree" in capsys.readouterr().err
