"""Cameras: the :class:`~.camera.Camera` type, its file formats and synthetic rigs, one module per job.

``camera`` (the type), ``cameras_json`` (3DGS ``cameras.json``, read and written), ``colmap``
(COLMAP models), ``nerfstudio`` (``transforms.json``), ``reader`` (whichever of those a path
holds: :func:`~.reader.read_cameras`) and ``rigs`` (cameras looking at a scene, for rendered views).
"""
