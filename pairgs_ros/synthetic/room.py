"""The room around the table of ``pairgs synth`` (emulation v2): a floor beyond the table, walls
as a far backdrop, and floaters in the free space in front of the cameras.

A trained capture of a tabletop is never a table floating in a void: the floor and the walls
behind it are reconstructed too, sparsely (few views see them, from far, and they are flat and
uniform), so their Gaussians are the scene's largest. Floaters are the Gaussians optimisation
leaves in empty space where few views constrain it, most of them close to the cameras. All of
it is background: no query targets it (label −1).
"""

from __future__ import annotations

from typing import List, Sequence, Tuple

import numpy as np

from ..io.cameras.camera import Camera

#: height of the table top above the floor (m): the table top is at z = 0
TABLE_HEIGHT = 0.75
#: half width of the square room (m) and the height of its walls above the floor
ROOM_HALF = 2.0
WALL_HEIGHT = 2.5
FLOOR_COLOR = (0.42, 0.40, 0.37)
WALL_COLOR = (0.82, 0.80, 0.76)


def room_meshes() -> List[Tuple[object, Tuple[float, float, float]]]:
    """(trimesh, base colour) of the floor and the four walls, their faces towards the table."""
    import trimesh

    floor_z = -TABLE_HEIGHT
    floor = trimesh.creation.box(extents=(2 * ROOM_HALF, 2 * ROOM_HALF, 0.02))
    floor.apply_translation([0, 0, floor_z - 0.01])
    meshes = [(floor, FLOOR_COLOR)]
    for axis in range(2):
        for side in (-1, 1):
            extents = [2 * ROOM_HALF, 2 * ROOM_HALF, WALL_HEIGHT]
            extents[axis] = 0.02
            wall = trimesh.creation.box(extents=extents)
            centre = [0.0, 0.0, floor_z + WALL_HEIGHT / 2]
            centre[axis] = side * (ROOM_HALF + 0.01)
            wall.apply_translation(centre)
            meshes.append((wall, WALL_COLOR))
    return meshes


def floater_centres(cameras: Sequence[Camera], count: int, rng: np.random.Generator,
                    near: float = 0.08, far: float = 0.6) -> np.ndarray:
    """(count, 3) points in free space inside the views of random cameras, ``near``–``far`` m in
    front of them, most of them close (distance drawn log-uniform): where few views constrain
    the optimisation, the floaters of a trained capture gather in front of the cameras."""
    if count == 0:
        return np.zeros((0, 3))
    which = rng.integers(len(cameras), size=count)
    depth = np.exp(rng.uniform(np.log(near), np.log(far), count))
    points = np.empty((count, 3))
    for index in np.unique(which):
        camera, rows = cameras[index], np.nonzero(which == index)[0]
        pixel = rng.uniform((0, 0), (camera.width, camera.height), (len(rows), 2))
        ray = np.column_stack([(pixel[:, 0] - camera.cx) / camera.fx, (pixel[:, 1] - camera.cy) / camera.fy,
                               np.ones(len(rows))])
        points[rows] = camera.center + (ray * depth[rows, None]) @ camera.rotation  # camera to world
    return points
