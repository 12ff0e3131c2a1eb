from types import SimpleNamespace

import numpy as np

from pairgs_ros.eval.baselines import lang_per_gaussian


def test_lang_per_gaussian_picks_the_best_threshold_of_its_sweep():
    # Gaussians 0..9 are the truth; their cosine with the query is 0.62, the rest's 0.41 (and
    # two distractors at 0.58): only thresholds in (0.58, 0.62] select exactly the truth.
    truth = np.zeros(40, bool)
    truth[:10] = True
    cosine = np.where(truth, 0.62, 0.41)
    cosine[20:22] = 0.58
    features = np.stack([cosine, np.sqrt(1 - cosine ** 2)], axis=1).astype(np.float32)
    gaussians = SimpleNamespace(means=np.zeros((40, 3), np.float32), opacities=np.ones(40, np.float32))
    scene = SimpleNamespace(queries=[{"text": "thing", "kind": "object", "targets": [1]}], truth=lambda query: truth,
                            noise=np.zeros(40, bool), inputs=SimpleNamespace(scene=gaussians))
    encoder = SimpleNamespace(encode=lambda texts: np.array([[1.0, 0.0]], np.float32))
    seen = np.ones(40, np.float32)
    seen[3] = 0.0  # no view saw Gaussian 3: selected, but not published (the default target options)
    answer = lang_per_gaussian(scene, encoder, features, seen, 0.0)
    assert 0.58 < answer.extra["threshold"] <= 0.62
    assert answer.indices[0].tolist() == list(range(10)) and answer.feature_dim == 2
    assert answer.targets[0].tolist() == [0, 1, 2] + list(range(4, 10))
