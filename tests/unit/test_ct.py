"""CT readers and bone isosurface: known volumes written here, read back."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pytest

from conformation.bones.ct import (MandibleError, Volume, VolumeError, head_frame, isosurface,
                             read_dicom_series, read_mhd, read_nrrd, read_volume,
                             split_mandible, write_nrrd)

DATA = Path(__file__).resolve().parents[2].parent / "shared" / "data"


def known_volume(shape=(7, 5, 4)):
    """int16 values that encode their own index: v = 100 i + 10 j + k."""
    i, j, k = np.meshgrid(*(np.arange(n) for n in shape), indexing="ij")
    return (100 * i + 10 * j + k).astype(np.int16)


def sphere_volume(radius=20.0, spacing=(2.0, 2.0, 2.0), centres=((0, 0, 0),), size=64.0):
    axes = [np.arange(-size / 2, size / 2 + 1e-9, s) for s in spacing]
    g = np.meshgrid(*axes, indexing="ij")
    d = np.full(g[0].shape, np.inf)
    for c in centres:
        d = np.minimum(d, np.sqrt(sum((g[k] - c[k]) ** 2 for k in range(3))) - radius)
    # Partial volume: a linear ramp over one voxel around the surface; bone 1000, air 0.
    data = 1000.0 * np.clip(0.5 - d / spacing[0], 0, 1)
    origin = [a[0] for a in axes]
    # Index axes along head x, y, z written as LPS directions (x = L, y = S, z = A = -P).
    directions = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])
    lps = [origin[0], -origin[2], origin[1]]
    return Volume(data.astype(np.float32), spacing, lps, directions, "LPS", "sphere")


def two_balls():
    """Radius 12 at y = 10 above radius 8 at y = -16 (head frame), 10 mm apart."""
    big = sphere_volume(radius=12.0, centres=((0, 10, 0),))
    small = sphere_volume(radius=8.0, centres=((0, -16, 0),))
    big.data = np.maximum(big.data, small.data)
    return big


# ----------------------------------------------------------------------------- NRRD


def test_nrrd_slice_stack_reads_every_slice_in_order(tmp_path):
    vol = known_volume()
    for k in range(vol.shape[2]):
        # One file per slice, x fastest: the C-order (j, i) array of slice k.
        vol[:, :, k].T.astype("<i2").tofile(tmp_path / f"s.{k + 1}")
    (tmp_path / "v.nhdr").write_text(
        "NRRD0004\ndimension: 3\nsizes: 7 5 4\nspacings: 3.2 3.2 1.5\nendian: little\n"
        "type: short\nencoding: raw\nspace: 3D-left-handed\ndata file: s.%d 1 4 1\n")
    got = read_volume(tmp_path / "v.nhdr")
    np.testing.assert_array_equal(got.data, vol)
    np.testing.assert_allclose(got.spacing, [3.2, 3.2, 1.5])
    assert got.space is None and head_frame(got) is None


def test_nrrd_slice_of_wrong_size_names_the_file(tmp_path):
    vol = known_volume()
    for k in range(vol.shape[2]):
        vol[:, :, k].T.astype("<i2").tofile(tmp_path / f"s.{k + 1}")
    (tmp_path / "s.3").write_bytes(b"\0" * 10)
    (tmp_path / "v.nhdr").write_text(
        "NRRD0004\ndimension: 3\nsizes: 7 5 4\nspacings: 1 1 1\ntype: short\n"
        "endian: little\nencoding: raw\ndata file: s.%d 1 4 1\n")
    with pytest.raises(VolumeError, match=r"s\.3: expected 70 bytes"):
        read_nrrd(tmp_path / "v.nhdr")
    (tmp_path / "s.3").unlink()
    with pytest.raises(VolumeError, match="1 of 4 files missing"):
        read_nrrd(tmp_path / "v.nhdr")


def test_nrrd_attached_gzip_round_trip(tmp_path):
    vol = Volume(known_volume().astype(np.float32), (0.5, 0.75, 2.0), (10.0, -4.0, 3.0),
                 np.array([[0, 1.0, 0], [1.0, 0, 0], [0, 0, -1.0]]), "LPS", "known")
    write_nrrd(tmp_path / "v.nrrd", vol)
    got = read_volume(tmp_path / "v.nrrd")
    np.testing.assert_array_equal(got.data, vol.data)
    np.testing.assert_allclose(got.affine(), vol.affine())
    assert got.space == "LPS"


def test_nrrd_header_errors(tmp_path):
    p = tmp_path / "bad.nrrd"
    p.write_text("NRRD0004\ndimension: 3\nsizes: 2 2 2\nspacings: 1 1 1\ntype: quaternion\n\n")
    with pytest.raises(VolumeError, match="field 'type'"):
        read_nrrd(p)
    p.write_text("NRRD0004\ndimension: 2\nsizes: 2 2\n\n")
    with pytest.raises(VolumeError, match="'dimension': expected 3, found 2"):
        read_nrrd(p)
    p.write_bytes(b"P6\n")
    with pytest.raises(VolumeError, match="NRRD000"):
        read_nrrd(p)
    p.write_text("NRRD0004\ndimension: three\nsizes: 2 2 2\n\n")
    with pytest.raises(VolumeError, match="'dimension': expected an integer, found 'three'"):
        read_nrrd(p)
    p.write_text("NRRD0004\ndimension: 3\nsizes: 2 2 2\nspacings: 1 1 1\ntype: short\nbyte skip: -x\n\n")
    with pytest.raises(VolumeError, match="'byte skip': expected an integer"):
        read_nrrd(p)


# ----------------------------------------------------------------------------- MetaImage


@pytest.mark.parametrize("msb", [False, True])
def test_mhd_reads_values_spacing_and_byte_order(tmp_path, msb):
    vol = known_volume()
    vol.transpose(2, 1, 0).astype(">i2" if msb else "<i2").tofile(tmp_path / "v.raw")
    (tmp_path / "v.mhd").write_text(
        f"ObjectType = Image\nNDims = 3\nDimSize = 7 5 4\nElementSpacing = 0.9 0.9 2.5\n"
        f"Offset = 1 2 3\nElementByteOrderMSB = {msb}\nElementType = MET_SHORT\n"
        f"ElementDataFile = v.raw\n")
    got = read_mhd(tmp_path / "v.mhd")
    np.testing.assert_array_equal(got.data, vol)
    np.testing.assert_allclose(got.origin, [1, 2, 3])
    assert got.space == "LPS"


def test_mhd_local_compressed(tmp_path):
    import zlib

    vol = known_volume()
    head = ("ObjectType = Image\nNDims = 3\nDimSize = 7 5 4\nElementSpacing = 1 1 1\n"
            "CompressedData = True\nElementType = MET_SHORT\nElementDataFile = LOCAL\n")
    payload = zlib.compress(vol.transpose(2, 1, 0).astype("<i2").tobytes())
    (tmp_path / "v.mha").write_bytes(head.encode() + payload)
    np.testing.assert_array_equal(read_volume(tmp_path / "v.mha").data, vol)


# ----------------------------------------------------------------------------- DICOM


def write_dicom_series(folder, vol, *, spacing=(0.8, 0.6), gap=2.0, positions=None,
                       rows_override=None):
    """A CT series by pydicom: slice k of ``vol`` (i columns, j rows), axial, shuffled names."""
    import pydicom  # noqa: F401
    from pydicom.dataset import FileDataset, FileMetaDataset
    from pydicom.uid import CTImageStorage, ExplicitVRLittleEndian, generate_uid

    folder.mkdir(exist_ok=True)
    series = generate_uid()
    nk = vol.shape[2]
    order = np.random.default_rng(1).permutation(nk)
    for k in range(nk):
        meta = FileMetaDataset()
        meta.MediaStorageSOPClassUID = CTImageStorage
        meta.MediaStorageSOPInstanceUID = generate_uid()
        meta.TransferSyntaxUID = ExplicitVRLittleEndian
        ds = FileDataset(str(folder / f"f{order[k]:03d}.dcm"), {}, file_meta=meta,
                         preamble=b"\0" * 128)
        ds.SOPClassUID = CTImageStorage
        ds.SOPInstanceUID = meta.MediaStorageSOPInstanceUID
        ds.SeriesInstanceUID = series
        ds.Modality = "CT"
        ds.ImageOrientationPatient = [1, 0, 0, 0, 1, 0]
        z = positions[k] if positions is not None else -50.0 + gap * k
        ds.ImagePositionPatient = [-10.0, -20.0, z]
        ds.PixelSpacing = [spacing[1], spacing[0]]          # between rows, between columns
        img = vol[:, :, k].T                               # (rows j, columns i)
        if rows_override is not None and k == 2:
            img = img[:-1]
        ds.Rows, ds.Columns = img.shape
        ds.SamplesPerPixel = 1
        ds.PhotometricInterpretation = "MONOCHROME2"
        ds.BitsAllocated = ds.BitsStored = 16
        ds.HighBit = 15
        ds.PixelRepresentation = 1
        ds.RescaleSlope = 1.0
        ds.RescaleIntercept = -1024.0
        ds.PixelData = np.ascontiguousarray(img.astype("<i2")).tobytes()
        ds.save_as(folder / f"f{order[k]:03d}.dcm", enforce_file_format=True)
    (folder / "notes.txt").write_text("not DICOM")


def test_dicom_series_sorted_rescaled_and_placed(tmp_path):
    vol = known_volume()
    write_dicom_series(tmp_path / "dcm", vol)
    got = read_volume(tmp_path / "dcm")
    np.testing.assert_array_equal(got.data, vol.astype(np.float32) - 1024.0)
    np.testing.assert_allclose(got.spacing, [0.8, 0.6, 2.0])
    # Voxel (i, j, k) at LPS (-10 + 0.8 i, -20 + 0.6 j, -50 + 2 k); head = (L, S, A = -P).
    m = head_frame(got)
    np.testing.assert_allclose(m @ [1, 2, 3, 1], [-9.2, -44.0, 18.8, 1.0])


def test_dicom_uneven_slice_spacing_is_refused(tmp_path):
    vol = known_volume()
    write_dicom_series(tmp_path / "dcm", vol, positions=[0.0, 2.0, 4.0, 7.0])
    with pytest.raises(VolumeError, match="inconsistent slice spacing: gap 3.000 mm"):
        read_dicom_series(tmp_path / "dcm")


def test_dicom_inconsistent_slice_size_is_refused(tmp_path):
    write_dicom_series(tmp_path / "dcm", known_volume(), rows_override=True)
    with pytest.raises(VolumeError, match="inconsistent slices: Rows x Columns"):
        read_dicom_series(tmp_path / "dcm")


# ----------------------------------------------------------------------------- surfaces


def test_isosurface_of_a_sphere_is_at_its_radius_in_the_head_frame():
    vol = sphere_volume(spacing=(2.0, 1.5, 2.5))
    surf = isosurface(vol, iso=500.0)
    r = np.linalg.norm(surf.vertices, axis=1)
    assert surf.frame == "head"
    assert abs(r.mean() - 20.0) < 0.3 and r.std() < 0.3
    # Outward winding: the signed volume is positive and close to the sphere's.
    tri = surf.vertices[surf.faces]
    volume = np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6
    assert volume == pytest.approx(4 / 3 * np.pi * 20 ** 3, rel=0.03)


def test_default_threshold_lies_between_tissue_and_bone():
    vol = sphere_volume()
    vol.data[:] = np.where(vol.data > 500, 1000.0, np.where(np.abs(
        np.indices(vol.shape)[0] - vol.shape[0] / 2) < 12, 40.0, -1000.0))
    iso = isosurface(vol).iso
    assert 40.0 < iso < 1000.0


def test_components_and_mandible_split():
    # Two balls, the smaller one below is the "mandible"; a one-voxel speck is dropped.
    vol = two_balls()
    vol.data[1, 1, 1] = 1000.0
    surf = isosurface(vol, iso=500.0)
    assert len(surf.components) == 2
    (sv, _), (mv, _) = split_mandible(surf.vertices, surf.faces)
    assert sv[:, 1].mean() == pytest.approx(10, abs=0.5)
    assert mv[:, 1].mean() == pytest.approx(-16, abs=0.5)
    # By a cut plane through y = -2, normal down toward the mandible: the same split.
    (sv2, _), (mv2, _) = split_mandible(surf.vertices, surf.faces,
                                        plane=((0, -2, 0), (0, -1, 0)))
    assert len(mv2) == len(mv) and len(sv2) == len(sv)
    one = isosurface(vol, iso=500.0, keep=1)
    with pytest.raises(MandibleError, match="one connected piece"):
        split_mandible(one.vertices, one.faces)


def test_axes_code():
    vol = Volume(np.zeros((3, 3, 3)), (3.2, 3.2, 1.5))
    m = head_frame(vol, "LPI")
    np.testing.assert_allclose(m[:3, :3] @ [1, 1, 1], [3.2, -1.5, -3.2])
    with pytest.raises(VolumeError, match="axes"):
        head_frame(vol, "LLI")


def test_ct_command_writes_surface_and_bones(tmp_path):
    from talkinghead.cmd_shapes import register_ct

    import trimesh
    vol = two_balls()
    write_nrrd(tmp_path / "v.nrrd", vol)
    parser = argparse.ArgumentParser()
    register_ct(parser.add_subparsers(), argparse.HelpFormatter)
    args = parser.parse_args(["ct", str(tmp_path / "v.nrrd"), "--iso", "500", "-o",
                              str(tmp_path / "s.ply"), "--mandible", str(tmp_path / "m.ply"),
                              "--quiet"])
    assert args.run(args) == 0
    jaw = trimesh.load(tmp_path / "m.ply", process=False)
    assert jaw.vertices[:, 1].mean() == pytest.approx(-16, abs=0.5)
    args = parser.parse_args(["ct", str(tmp_path / "v.nrrd"), "--iso", "5000", "-o",
                              str(tmp_path / "t.ply"), "--quiet"])
    with pytest.raises(VolumeError, match="outside the volume's range"):
        args.run(args)
    assert not (tmp_path / "t.ply").exists()
    # One piece and a mandible asked for: an error, and no surface written either.
    args = parser.parse_args(["ct", str(tmp_path / "v.nrrd"), "--iso", "500", "--keep", "1",
                              "-o", str(tmp_path / "u.ply"), "--mandible",
                              str(tmp_path / "j.ply"), "--quiet"])
    with pytest.raises(MandibleError, match="give a cut plane"):
        args.run(args)
    assert not (tmp_path / "u.ply").exists()


# ----------------------------------------------------------------------------- data


@pytest.mark.data
def test_headsq_slice_stack_and_bone_surface():
    header = DATA / "ct-headsq" / "headsq" / "quarter.nhdr"
    if not header.is_file():
        pytest.skip(f"{header} absent (shared data not installed)")
    vol = read_volume(header)
    assert vol.shape == (64, 64, 93) and vol.data.dtype == np.int16
    np.testing.assert_allclose(vol.spacing, [3.2, 3.2, 1.5])
    surf = isosurface(vol, axes="LPI")
    extent = surf.vertices.max(axis=0) - surf.vertices.min(axis=0)
    # Bone fills most of the 205 x 140 x 205 mm box (x, y, z in the head frame).
    assert len(surf.vertices) > 10000
    assert np.all(extent > [120, 120, 140]) and np.all(extent < [205, 140, 205])
    assert 1000 < surf.iso < 2500
