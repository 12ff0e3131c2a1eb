import numpy as np
import pytest

from pairgs_ros.errors import PairGSError
from pairgs_ros.io.cameras.camera import Camera
from pairgs_ros.io.features import read_language_features, write_meta, write_view


def _segments(h=6, w=8):
    seg = np.full((4, h, w), -1, dtype=np.int32)
    seg[0, :3] = 0
    seg[0, 3:, :4] = 2  # row 1 unused at level 0
    seg[1] = 3
    seg[2, :, :2] = 4
    seg[3] = 5
    return seg


def _features(rows=6, dim=5):
    return np.arange(rows * dim, dtype=np.float32).reshape(rows, dim)


def test_levels_have_local_ids(tmp_path):
    write_view(tmp_path, "frame_1", _segments(), _features())
    features = read_language_features(tmp_path)
    assert [v.stem for v in features.views] == ["frame_1"] and features.dim == 5
    level = features.views[0].level(0)
    assert level.rows.tolist() == [0, 2] and level.n_masks == 2
    assert level.mask_ids[0, 0] == 0 and level.mask_ids[5, 0] == 1 and level.mask_ids[5, 7] == -1
    np.testing.assert_array_equal(level.features, _features()[[0, 2]])
    assert features.views[0].level(2).mask_ids[0, 5] == -1
    assert features.views[0].level(3).rows.tolist() == [5]


def test_match_scales_cameras_and_reports_unmatched(tmp_path):
    write_view(tmp_path, "a", _segments(), _features())
    write_view(tmp_path, "b", _segments(), _features())
    cameras = [Camera(np.eye(4), 100, 100, 40, 30, 80, 60, "images/a.jpg"),
               Camera(np.eye(4), 100, 100, 40, 30, 80, 60, "c.jpg")]
    with pytest.warns(UserWarning) as record:
        matched = read_language_features(tmp_path).match(cameras)
    assert matched.unmatched_views == ["b"] and matched.unmatched_cameras == ["c.jpg"]
    assert len(record) == 2
    (camera,) = matched.cameras
    assert (camera.width, camera.height, camera.fx, camera.cx) == (8, 6, 10, 4)


def test_meta(tmp_path):
    write_view(tmp_path, "a", _segments(), _features())
    write_meta(tmp_path, "minilm", 5)
    assert read_language_features(tmp_path).encoder == "minilm"
    write_meta(tmp_path, "minilm", 7)
    with pytest.raises(PairGSError, match="declares dim 7"):
        read_language_features(tmp_path)


def test_segments_without_features(tmp_path):
    write_view(tmp_path, "a", _segments(), _features())
    (tmp_path / "a_f.npy").unlink()
    with pytest.raises(PairGSError, match="a_s.npy: has no matching a_f.npy"):
        read_language_features(tmp_path)


def test_index_beyond_rows(tmp_path):
    write_view(tmp_path, "a", _segments(), _features(rows=4))
    with pytest.raises(PairGSError, match="mask index 5 beyond the 4 rows"):
        read_language_features(tmp_path)


def test_levels_of_different_sizes(tmp_path):
    ragged = np.empty(4, dtype=object)
    for level in range(4):
        ragged[level] = np.zeros((6 - level, 8), dtype=np.int32)
    np.save(tmp_path / "a_s.npy", ragged, allow_pickle=True)
    np.save(tmp_path / "a_f.npy", _features())
    with pytest.raises(PairGSError, match="levels of different sizes"):
        read_language_features(tmp_path)


def test_wrong_number_of_levels(tmp_path):
    np.save(tmp_path / "a_s.npy", np.zeros((3, 6, 8), dtype=np.int32))
    np.save(tmp_path / "a_f.npy", _features())
    with pytest.raises(PairGSError, match=r"expected \(4, H, W\)"):
        read_language_features(tmp_path)


def test_dimension_mismatch_between_views(tmp_path):
    write_view(tmp_path, "a", _segments(), _features(dim=5))
    write_view(tmp_path, "b", _segments(), _features(dim=4))
    with pytest.raises(PairGSError, match="different feature dimensions"):
        read_language_features(tmp_path)
