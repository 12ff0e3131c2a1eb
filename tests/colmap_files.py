"""Write small COLMAP models (cameras/images, .bin or .txt) for the reader tests."""

import struct

MODEL_IDS = {"SIMPLE_PINHOLE": 0, "PINHOLE": 1, "SIMPLE_RADIAL": 2, "RADIAL": 3, "OPENCV": 4}


def write_model(folder, cameras, images, binary=True):
    """cameras: [(id, model, w, h, params)]; images: [(id, qvec, tvec, camera_id, name)]."""
    folder.mkdir(parents=True, exist_ok=True)
    if binary:
        data = struct.pack("<Q", len(cameras))
        for cam_id, model, w, h, params in cameras:
            data += struct.pack("<iiQQ", cam_id, MODEL_IDS[model], w, h) + struct.pack(f"<{len(params)}d", *params)
        (folder / "cameras.bin").write_bytes(data)
        data = struct.pack("<Q", len(images))
        for img_id, q, t, cam_id, name in images:
            data += struct.pack("<i7di", img_id, *q, *t, cam_id) + name.encode() + b"\x00"
            data += struct.pack("<Q", 2) + struct.pack("<ddq", 1.0, 2.0, -1) * 2
        (folder / "images.bin").write_bytes(data)
    else:
        lines = ["# Camera list"] + [f"{c[0]} {c[1]} {c[2]} {c[3]} " + " ".join(map(str, c[4])) for c in cameras]
        (folder / "cameras.txt").write_text("\n".join(lines) + "\n")
        lines = ["# Image list"]
        for img_id, q, t, cam_id, name in images:
            lines.append(f"{img_id} {' '.join(map(str, q))} {' '.join(map(str, t))} {cam_id} {name}")
            lines.append("1.0 2.0 -1")
        (folder / "images.txt").write_text("\n".join(lines) + "\n")
