import numpy as np

from pairgs_ros.synthetic.layout import OBJECT_NAMES, build_layout, select_objects


def test_every_object_is_placed_and_every_piece_names_an_entity():
    layout = build_layout(np.random.default_rng(0))
    names = {e.name for e in layout.entities}
    assert set(OBJECT_NAMES) | {"table", "mug handle", "duck head", "camera lens"} <= names
    assert all(e.id == i for i, e in enumerate(layout.entities))
    assert {p.entity for p in layout.pieces} <= set(range(len(layout.entities)))
    objects = {e.id for e in layout.entities if e.parent < 0}
    assert all(e.parent in objects for e in layout.entities if e.parent >= 0)
    for piece in layout.pieces:  # everything stands on the table top (z = 0) or above it
        assert piece.mesh.bounds[0, 2] >= -0.031


def test_a_subset_keeps_the_table_the_named_objects_and_their_parts():
    layout = build_layout(np.random.default_rng(0))
    kept = select_objects(layout, ("mug", "jenga block"))
    by_id = {e.id: e.name for e in layout.entities}
    assert {by_id[p.entity] for p in kept.pieces} == {"table", "mug", "mug handle", "jenga block"}
    assert kept.entities == layout.entities  # ids keep indexing the same entities
    assert [by_id[a] for pair in kept.touching for a in pair] == ["jenga block", "jenga block"]
    assert set(kept.plural) == {"jenga blocks"}
    assert select_objects(layout, ("duck",)).plural == {}
    assert select_objects(layout, ()) is layout
