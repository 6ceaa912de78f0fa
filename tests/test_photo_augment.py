"""The augmentation toward real photographs (model/photo_augment.py, TrainConfig.real_augment)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from activehof.model.config import TrainConfig
from activehof.model.photo_augment import real_photo_augment


def disc_images(v: int = 8, size: int = 32) -> torch.Tensor:
    """v masked images: a grey-green disc on black."""
    yy, xx = torch.meshgrid(torch.arange(size), torch.arange(size), indexing="ij")
    disc = (((yy - size / 2) ** 2 + (xx - size / 2) ** 2) < (size / 3) ** 2).float()
    colour = torch.tensor([0.4, 0.6, 0.3]).view(3, 1, 1)
    return (disc * colour).expand(v, 3, size, size).clone()


def test_strength_zero_is_the_identity_and_the_draws_are_seeded():
    imgs = disc_images()
    assert real_photo_augment(imgs, np.random.default_rng(0), 0.0) is imgs
    a = real_photo_augment(imgs, np.random.default_rng(1), 0.8)
    b = real_photo_augment(imgs, np.random.default_rng(1), 0.8)
    assert torch.equal(a, b)


def test_the_images_change_as_photographs_do_and_stay_masked():
    imgs = disc_images(32)
    out = real_photo_augment(imgs, np.random.default_rng(2), 1.0)
    assert out.shape == imgs.shape and out.min() >= 0 and out.max() <= 1
    mask = imgs.sum(1) > 0
    grown = torch.nn.functional.max_pool2d(mask[:, None].float(), 3, 1, 1)[:, 0] > 0
    assert float(out.sum(1)[~grown].abs().max()) == 0.0  # nothing beyond a 1-pixel fringe
    gains = (out.sum(1)[mask] / imgs.sum(1)[mask]).mean()
    assert not torch.isclose(gains, torch.tensor(1.0), atol=1e-3)  # exposure moved
    areas = (out.sum(1) > 0).sum((1, 2)).float() / mask[0].sum()
    assert areas.min() < 0.97 and areas.max() > 1.03  # some masks eroded or holed, some grown
    ratio = out[:, 0].sum((1, 2)) / out[:, 1].sum((1, 2)).clamp_min(1e-6)
    assert ratio.std() > 0.01  # white balance differs between images


def test_bad_strength_is_refused():
    with pytest.raises(ValueError, match="real_augment"):
        TrainConfig(real_augment=1.5)
    with pytest.raises(ValueError, match="strength"):
        real_photo_augment(disc_images(1), np.random.default_rng(0), -0.1)


def test_the_training_batches_use_it_when_asked():
    from activehof.model.config import ModelConfig
    from activehof.model.torch_dataset import KViewSampler, ObjectSamples

    images = (disc_images(4) * 255).to(torch.uint8)
    obj = ObjectSamples("o", images, np.tile(np.eye(4), (4, 1, 1)),
                        np.zeros((64, 3), np.float32))
    model = ModelConfig(image_size=32, fov_x_deg=42.6, fov_y_deg=42.6)

    def batch(strength: float) -> torch.Tensor:
        train = TrainConfig(color_jitter=0, scale_jitter=0, shift_jitter=0, n_target=64,
                            n_points=64, max_views=4, real_augment=strength)
        sampler = KViewSampler([obj], train, model, augment=True)
        return sampler.batch([0], np.random.default_rng(0), k=4).images

    clean = batch(0.0)
    assert torch.isclose(clean.sum(), images.float().sum() / 255)  # the views, untouched
    assert not torch.equal(batch(1.0), clean)
