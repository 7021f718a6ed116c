"""A photo whose size is not its camera's calibrated size is a BuildError naming the photo file."""

import numpy as np
import pytest

from conformation.appearance.cameras import from_runtime_camera
from conformation.appearance.unwrap import rasterise_uv, unwrap_frame
from conformation.speaker.settings import BuildError
from render.images import write_image
from runtime.camera import Camera
from runtime.errors import InputError


def plane():
    """Two triangles facing +z, uv over the unit square."""
    vertices = np.array([[-50, -50, 0], [50, -50, 0], [50, 50, 0], [-50, 50, 0]], float)
    faces = np.array([[0, 1, 2], [0, 2, 3]])
    return vertices, faces, vertices[:, :2] / 100 + 0.5


def camera(size):
    return from_runtime_camera(Camera(eye=(0.0, 0.0, 300.0), target=(0.0, 0.0, 0.0), fov_y=30.0), size, name="front")


def test_a_photo_file_of_the_calibrated_size_unwraps(tmp_path):
    vertices, faces, uv = plane()
    path = tmp_path / "f0000_front.png"
    write_image(path, np.full((48, 64, 3), 128, np.uint8))
    image, seen, _ = unwrap_frame(vertices, rasterise_uv(uv, faces, (16, 16)), [path], [camera((64, 48))])
    assert seen.any() and np.allclose(image[seen], 128 / 255, atol=1e-6)


@pytest.mark.parametrize("found", [(48, 64), (64, 47), (32, 24)])
def test_a_photo_file_of_another_size_names_the_file_expected_and_found(tmp_path, found):
    vertices, faces, uv = plane()
    path = tmp_path / "f0000_front.png"
    write_image(path, np.zeros((found[1], found[0], 3), np.uint8))
    with pytest.raises(BuildError) as info:
        unwrap_frame(vertices, rasterise_uv(uv, faces, (16, 16)), [path], [camera((64, 48))])
    assert str(info.value) == (f"{path}: size: expected 64x48 pixels (camera 'front' is calibrated for that), "
                               f"found {found[0]}x{found[1]}")
    assert isinstance(info.value, InputError)


def test_a_photo_file_with_two_channels_names_the_file(tmp_path):
    vertices, faces, uv = plane()
    import OpenImageIO as oiio
    path = tmp_path / "grey_alpha.png"
    out = oiio.ImageOutput.create(str(path))
    out.open(str(path), oiio.ImageSpec(64, 48, 2, "uint8"))      # grey and alpha: PNG holds it
    out.write_image(np.zeros((48, 64, 2), np.uint8))
    out.close()
    with pytest.raises(BuildError, match=rf"^{path}: channels: expected an \(H, W\[, 1\|3\|4\]\) image, found shape"):
        unwrap_frame(vertices, rasterise_uv(uv, faces, (16, 16)), [path], [camera((64, 48))])
