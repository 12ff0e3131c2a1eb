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


def test_runs_on_a_generated_scene_and_reports_each_method(script, ci_scene, capsys):
    assert script.main([ci_scene, "--methods", "pairgs,centre-index-only"]) == 0
    out = capsys.readouterr().out
    for method in ("pairgs", "centre-index-only"):
        assert re.search(rf"^{method}\n  NOISE share of visible views: object ", out, re.M)
    assert len(re.findall(r"best node's IoU per entity: mean 0\.\d{3}", out)) == 2
    assert len(re.findall(r"object Gaussians in no root: (none|0\.\d{3}, rendering)", out)) == 2


def test_an_unknown_method_exits_2(script, capsys):
    assert script.main(["scene", "--methods", "no-completion"]) == 2
    assert "no ablation of the graph or the tree" in capsys.readouterr().err
