"""Videos made of the images scikit-image ships, for the camera tests (the ``vision`` extra).

``data.astronaut()`` has a face OpenCV's Haar cascade finds; ``data.camera()`` (a
photographer seen from the side) and a blank frame have none.
"""

from __future__ import annotations

from pathlib import Path

import pytest

cv2 = pytest.importorskip("cv2", reason="the camera tests need the vision extra (opencv-python-headless<5)")
data = pytest.importorskip("skimage.data", reason="the camera tests need scikit-image")

import numpy as np  # noqa: E402

SIZE = 512


def frames() -> dict[str, np.ndarray]:
    """The three frames, BGR, 512 x 512: ``face``, ``photographer`` and ``blank``."""
    astronaut = cv2.cvtColor(data.astronaut(), cv2.COLOR_RGB2BGR)
    camera = cv2.cvtColor(data.camera(), cv2.COLOR_GRAY2BGR)
    return {"face": astronaut, "photographer": camera, "blank": np.zeros_like(astronaut)}


def write_video(path: Path, plan: list[tuple[str, int]], fps: float = 5.0) -> Path:
    """A Motion-JPEG AVI at ``path`` of ``plan``'s frames in order: [(name, count), ...]."""
    images = frames()
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (SIZE, SIZE))
    assert writer.isOpened(), f"OpenCV cannot write {path}"
    try:
        for name, count in plan:
            for _ in range(count):
                writer.write(images[name])
    finally:
        writer.release()
    return path


#: 4 blank frames, the face in frames 4-9, the photographer in 10-15, blank again 16-19
PLAN = [("blank", 4), ("face", 6), ("photographer", 6), ("blank", 4)]
FACE_FRAMES = range(4, 10)
