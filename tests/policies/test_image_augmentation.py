"""Image preprocessing of the JUICER encoders: front randomly cropped, wrist only resized, per-sample photometrics."""

import torch
import torchvision.transforms.functional as TF  # noqa: N812

from lerobot_juicer.policies.juicer_diffusion.modeling_juicer_diffusion import (
    JuicerImageAugmentation,
    JuicerRgbEncoder,
    random_crop_per_sample,
)
from tests.policies._helpers import IMG_H, IMG_W, tiny_diffusion_config

MEAN = torch.tensor((0.485, 0.456, 0.406)).view(1, 3, 1, 1)
STD = torch.tensor((0.229, 0.224, 0.225)).view(1, 3, 1, 1)


def _unnormalise(x):
    return x * STD + MEAN


def _marker_image(n=4):
    """Dark images with one bright square whose position differs per sample."""
    x = torch.full((n, 3, IMG_H, IMG_W), 0.1)
    for i in range(n):
        y0, x0 = 10 + 8 * i, 12 + 10 * i
        x[i, :, y0 : y0 + 8, x0 : x0 + 8] = 0.9
    return x


def _centroid(img):
    """Centroid (row, col) of the bright pixels of (3, H, W), in relative coordinates."""
    m = (img.mean(0) > 0.5).float()
    rows = torch.arange(m.shape[0]).float()[:, None]
    cols = torch.arange(m.shape[1]).float()[None, :]
    return torch.stack([(m * rows).sum() / m.sum() / m.shape[0], (m * cols).sum() / m.sum() / m.shape[1]])


def _encoders(**overrides):
    cfg = tiny_diffusion_config(**overrides)
    return JuicerRgbEncoder(cfg, crop=True), JuicerRgbEncoder(cfg, crop=False)


def test_wrist_view_is_resized_never_cropped_front_is_randomly_cropped():
    front, wrist = _encoders(image_augmentation=False)
    front.train(), wrist.train()
    x = _marker_image()
    expected_wrist = TF.resize(x, [56, 56], antialias=True)
    outs_front = []
    for _ in range(5):
        w = _unnormalise(wrist.preprocess(x))
        torch.testing.assert_close(w, expected_wrist, atol=1e-5, rtol=0)  # deterministic, the whole view
        f = _unnormalise(front.preprocess(x))
        assert f.shape == (4, 3, 56, 56)
        outs_front.append(f)
    # Random crops: they differ between calls and between samples, and each is a crop of the input.
    assert any(not torch.allclose(outs_front[0], o) for o in outs_front[1:])
    f = outs_front[0]
    for i in range(4):
        found = any(
            torch.allclose(f[i], x[i, :, top : top + 56, left : left + 56], atol=1e-5)
            for top in range(0, IMG_H - 56 + 1)
            for left in range((IMG_W - 72) // 2, (IMG_W - 72) // 2 + 72 - 56 + 1)  # inside the 64x72 region
        )
        assert found, f"front sample {i} is not a crop of the 64x72 centred region"
    # Evaluation: centre crop for the front view, the same resize for the wrist view.
    front.eval(), wrist.eval()
    torch.testing.assert_close(_unnormalise(front.preprocess(x)), TF.center_crop(x, [56, 56]), atol=1e-5, rtol=0)
    torch.testing.assert_close(_unnormalise(wrist.preprocess(x)), expected_wrist, atol=1e-5, rtol=0)


def test_augmentation_keeps_wrist_geometry_and_differs_per_sample():
    _, wrist = _encoders()  # colour jitter 0.3 + blur on
    wrist.train()
    x = _marker_image(1).repeat(6, 1, 1, 1)  # the same image six times
    out = _unnormalise(wrist.preprocess(x))
    plain = TF.resize(x, [56, 56], antialias=True)
    assert not torch.allclose(out, plain, atol=1e-3)  # photometric changes happened
    per_sample = [out[i] for i in range(6)]
    assert any(not torch.allclose(per_sample[0], o, atol=1e-4) for o in per_sample[1:])  # drawn per sample
    # The marker has not moved: no crop or shift of the wrist view.
    c_plain = _centroid(plain[0])
    for img in out:
        bright = img.mean(0)
        mask_img = (bright > (bright.max() + bright.min()) / 2).float().unsqueeze(0).repeat(3, 1, 1)
        torch.testing.assert_close(_centroid(mask_img), c_plain, atol=0.03, rtol=0)
    wrist.eval()  # never at evaluation
    torch.testing.assert_close(_unnormalise(wrist.preprocess(x)), plain, atol=1e-5, rtol=0)


def test_colour_jitter_and_blur_match_torchvision_for_fixed_parameters():
    aug = JuicerImageAugmentation((0.3, 0.3, 0.3, 0.3), 5, (0.01, 2.0))
    x = torch.rand(2, 3, 20, 24)
    # Hue round trip and hue shift vs torchvision.
    from lerobot_juicer.policies.juicer_diffusion.modeling_juicer_diffusion import _hsv_to_rgb, _rgb_to_hsv

    torch.testing.assert_close(_hsv_to_rgb(_rgb_to_hsv(x)), x, atol=1e-5, rtol=0)
    hsv = _rgb_to_hsv(x)
    shifted = _hsv_to_rgb(torch.stack((torch.remainder(hsv[:, 0] + 0.2, 1.0), hsv[:, 1], hsv[:, 2]), dim=1))
    torch.testing.assert_close(shifted, TF.adjust_hue(x, 0.2), atol=1e-4, rtol=0)
    # Blur with sigma fixed equals torchvision's gaussian_blur.
    aug.blur_sigma = (1.3, 1.3)
    torch.testing.assert_close(aug.gaussian_blur(x), TF.gaussian_blur(x, [5, 5], [1.3, 1.3]), atol=1e-5, rtol=0)
    out = aug(x)
    assert out.shape == x.shape and out.min() >= 0 and out.max() <= 1


def test_random_crop_per_sample_shapes_and_bounds():
    x = torch.arange(2 * 1 * 10 * 12, dtype=torch.float32).view(2, 1, 10, 12)
    for _ in range(10):
        out = random_crop_per_sample(x, (4, 5), region=(6, 8))
        assert out.shape == (2, 1, 4, 5)
        for i in range(2):
            r0, c0 = divmod(int(out[i, 0, 0, 0].item()) - i * 120, 12)
            assert 2 <= r0 <= 4 and 2 <= c0 <= 5  # inside the centred 6x8 region
