"""Reading DiLiGenT folders as they are: 16-bit kept, lights, intensities, mask, GT frame."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from camoptics.radiometry.photometric.io import (
    is_diligent_folder,
    read_diligent,
    read_image_stack,
    read_mask,
    read_normal_map,
)
from tests.conftest import ROOT, shared_path

SAMPLE = ROOT / "data" / "photometric_sample"


def test_bundled_sample_reads_with_its_truth():
    ds = read_diligent(SAMPLE)
    assert ds.images.dtype == np.uint16 and ds.images.shape == (12, 128, 128, 3)
    assert ds.lights.shape == (12, 3) and ds.intensities.shape == (12, 3)
    np.testing.assert_allclose(np.linalg.norm(ds.lights, axis=1), 1.0, atol=1e-8)
    assert ds.mask.dtype == bool and ds.mask.sum() == 6288
    assert ds.normals_gt.shape == (128, 128, 3) and ds.normals_gt.dtype == np.float32
    assert ds.to_dict()["n_images"] == 12 and ds.shape == (128, 128)


def test_count_mismatch_and_size_mismatch_are_one_line_errors(tmp_path):
    folder = tmp_path / "obj"
    shutil.copytree(SAMPLE, folder)
    lines = (folder / "light_directions.txt").read_text().splitlines()
    (folder / "light_directions.txt").write_text("\n".join(lines[:-1]) + "\n")
    with pytest.raises(ValueError, match="has 11 lights, expected 12"):
        read_diligent(folder)
    from camoptics.core.io import write_image

    write_image(tmp_path / "small.png", np.zeros((10, 12, 3), np.uint16))
    with pytest.raises(ValueError, match="different sizes"):
        read_image_stack([SAMPLE / "001.png", tmp_path / "small.png"])
    with pytest.raises(ValueError, match="expected a DiLiGenT folder"):
        read_diligent(tmp_path)
    assert not is_diligent_folder(tmp_path) and is_diligent_folder(SAMPLE)


def test_normal_map_formats_round_trip(tmp_path):
    from camoptics.core.io import write_image

    n = np.load(SAMPLE / "normal_gt.npy")
    mask = read_mask(SAMPLE / "mask.png")
    np.save(tmp_path / "n.npy", n)
    np.testing.assert_array_equal(read_normal_map(tmp_path / "n.npy"), n)
    png = np.where(mask[..., None], np.round((n + 1) / 2 * 65535), 0).astype(np.uint16)
    write_image(tmp_path / "n.png", png)
    back = read_normal_map(tmp_path / "n.png").astype(np.float64)
    from camoptics.radiometry.photometric.stereo import angular_error_deg

    assert angular_error_deg(back, n, mask).max() < 0.01  # 16-bit quantisation
    with pytest.raises(ValueError, match="mask"):
        read_mask(SAMPLE / "mask.png", (10, 10))


@pytest.mark.slow
@pytest.mark.shared_data
def test_diligent_ball_is_read_as_published():
    ds = read_diligent(shared_path("photometric", "diligent_ball"))
    # research/photometric.md section 8: 16-bit PNGs must stay 16-bit (imageio gives 8-bit).
    assert ds.images.dtype == np.uint16 and int(ds.images.max()) > 255
    assert ds.images.shape == (96, 512, 612, 3)
    assert ds.intensities.shape == (96, 3) and ds.mask.sum() == 15791
    # GT mean normal over the mask is (0, 0, 0.664): viewer frame, rows top-down.
    mean = ds.normals_gt[ds.mask].mean(axis=0)
    np.testing.assert_allclose(mean, [0.0, 0.0, 0.664], atol=0.01)
    assert ds.names[0] == "001.png" and len(ds.names) == 96


def test_bundled_sample_is_what_the_documented_command_writes(tmp_path):
    # data/README.md: python -m camoptics.radiometry.photometric.sample --write-sample data/photometric_sample
    from camoptics.radiometry.photometric.sample import write_sample

    write_sample(str(tmp_path))
    for f in sorted(SAMPLE.iterdir()):
        if f.name != "render.json":  # it records the output folder
            assert f.read_bytes() == (tmp_path / f.name).read_bytes(), f.name
