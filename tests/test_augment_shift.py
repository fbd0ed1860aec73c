"""pi_tac's shift augmentation (models.augment.shift_grasp): the image moves with the part, the label follows
grasp_offset's convention, and on the simulated DIGIT a shifted image matches the image of the shifted grasp."""
import numpy as np
import pytest
import torch

from drivers import frames
from models import train as train_module
from models.config import get_config
from models.augment import shift_grasp, shift_grasp_by
from models.data import resize_uint8, to_unit
from recordings import DatasetWriter, align_spec

PAD_HW_M = (0.016, 0.016 * 4 / 3)


def _dot(h=96, w=128, r=40, c=60):
    img = torch.zeros((1, 3, h, w))
    img[0, :, r, c] = 1.0
    return img


def _centroid(img):
    m = img[0, 0].numpy()
    rr, cc = np.mgrid[:m.shape[0], :m.shape[1]]
    return (m * rr).sum() / m.sum(), (m * cc).sum() / m.sum()


@pytest.mark.parametrize("beta", [0.0, 0.2, -0.15])
def test_image_moves_by_the_displacement_and_the_label_by_grasp_offsets_convention(beta):
    d = np.array([[0.5e-3, -0.3e-3]])  # part displacement (x, z) in F_G
    target = np.array([[1e-3, -4e-3, beta]])
    img, t = shift_grasp_by(_dot(), target, d, PAD_HW_M)
    r0, c0 = _centroid(_dot())
    r1, c1 = _centroid(img)
    assert c1 - c0 == pytest.approx(d[0, 0] / (PAD_HW_M[1] / 128), abs=1e-3)  # columns along +x of F_G
    assert r1 - r0 == pytest.approx(d[0, 1] / (PAD_HW_M[0] / 96), abs=1e-3)  # rows along +z of F_G
    # the part in the gripper frame, inv(grasp_offset), moved by d_G; beta unchanged
    before = frames.inv(frames.grasp_offset(*target[0]))
    after = frames.inv(frames.grasp_offset(*t[0]))
    assert np.allclose(after, frames.translation(d[0, 0], 0.0, d[0, 1]) @ before, atol=1e-12)


def test_random_shifts_stay_in_range_and_zero_is_the_identity():
    g = torch.Generator().manual_seed(0)
    target = np.zeros((500, 3))
    _, t = shift_grasp(torch.zeros((500, 3, 8, 8)), target, 0.5e-3, PAD_HW_M, g)
    assert np.abs(t[:, :2]).max() <= 0.5e-3 * np.sqrt(2) and np.abs(t[:, :2]).max() > 0.4e-3
    assert np.all(t[:, 2] == 0.0)
    img = torch.rand((2, 3, 8, 8))
    same, t0 = shift_grasp(img, target[:2], 0.0, PAD_HW_M, g)
    assert torch.equal(same, img) and np.array_equal(t0, target[:2])
    with pytest.raises(ValueError, match="expected >= 0"):
        shift_grasp(img, target[:2], -1e-3, PAD_HW_M, g)


def test_tactile_training_without_a_pad_size_names_the_option(tmp_path):
    with DatasetWriter(tmp_path / "align", align_spec((24, 32)), {"cell": "test"}, kind="align") as w:
        for g in range(8):
            w.append(dict(tactile_rgb=np.zeros((24, 32, 3), np.uint8), x_m=0.0, z_m=-4e-3, beta_rad=0.0,
                          T_R_G=np.eye(4), wrench_G=np.zeros(6), grasp_width_m=0.01, grasp_id=g))
    with pytest.raises(ValueError, match="--tactile-pad-hw-m"):
        train_module.train("tac", tmp_path / "align", tmp_path / "p.pt",
                           get_config("default", steps=1, batch_size=2, input_hw=(32, 32)), "default", 0)


def test_on_the_sim_a_shifted_image_matches_the_image_of_the_shifted_grasp():
    """The convention checked against the physical model: render the grasp g, shift its image by d, and
    compare with the rendered image of the label shift_grasp gives; the wrong direction must match worse."""
    from drivers.sim.cell import make_sim_cell
    from behaviours.grasp_sets import sim_grasp

    def image(g):
        cell = make_sim_cell(seed=0, initial_grasp=sim_grasp(g, (0.0, 0.0, 0.0)))
        frames_ = []
        for _ in range(5):
            frames_.append(cell.tactile.read())
            cell.clock.advance(0.05)
        return to_unit(resize_uint8(np.median(np.stack(frames_), 0).astype(np.uint8)[None], (96, 128)))

    g = np.array([[1e-3, -4e-3, 0.15]])
    d = np.array([[0.6e-3, -0.5e-3]])
    A = image(tuple(g[0]))
    shifted, t = shift_grasp_by(A, g, d, PAD_HW_M)
    wrong, _ = shift_grasp_by(A, g, -d, PAD_HW_M)
    B = image(tuple(t[0]))
    err, err_unshifted, err_wrong = ((x - B).abs().mean().item() for x in (shifted, A, wrong))
    assert err < 0.75 * err_unshifted and err < 0.5 * err_wrong, (err, err_unshifted, err_wrong)
