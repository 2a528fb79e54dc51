"""DFNet model: output types and shapes, feature taps, and weights handling with local files."""

import urllib.error

import pytest
import torch
from torchvision.models import efficientnet_b0

from dfnet.checkpoint import save_checkpoint
from dfnet.errors import CheckpointError, ConfigError
from dfnet.models.dfnet import DFNet, DFNetArch, DFNetOutput, build_dfnet, load_dfnet, model_payload
from dfnet.models.dfnet.backbones import VGG16_CONVS, VGG16_TAPS, imagenet_normalize
from dfnet.models.dfnet.weights import imagenet_cache_path, initialize_weights

SMALL = DFNetArch("vgg16", width_mult=0.125, adapt_channels=8, feature_channels=16)


def test_vgg16_full_width_is_torchvision_layout():
    m = DFNet(DFNetArch())
    assert m.backbone.tap_channels == (64, 256, 512)
    assert len(m.backbone.features) == 31  # conv layers, ReLUs and all five pools
    assert VGG16_TAPS == (2, 14, 28)
    assert all(isinstance(m.backbone.features[i], torch.nn.Conv2d) for i in VGG16_TAPS)
    convs = tuple(i for i, layer in enumerate(m.backbone.features) if isinstance(layer, torch.nn.Conv2d))
    assert convs == VGG16_CONVS and len(convs) == 13
    assert m.pose_head.in_features == 512 and m.pose_head.out_features == 12
    assert m.adapt[0][0].out_channels == 64 and m.adapt[0][2].out_channels == 128


@pytest.mark.parametrize("arch", [SMALL, DFNetArch("efficientnet_b0", 0.25, 8, 16)])
def test_forward_shapes(arch):
    torch.manual_seed(0)
    m = DFNet(arch)
    x = torch.rand(2, 3, 48, 64)
    out = m(x)
    assert isinstance(out, DFNetOutput)
    assert out.pose.shape == (2, 12)
    assert [tuple(f.shape) for f in out.features] == [(2, 16, 48, 64)] * 3
    out2 = m(x, levels=(2, 0))
    assert len(out2.features) == 2
    with pytest.raises(ValueError):
        m(x, levels=(3,))
    with pytest.raises(ValueError):
        m(torch.rand(2, 1, 48, 64))


def test_efficientnet_tap_strides():
    m = DFNet(DFNetArch("efficientnet_b0", 1.0, 8, 16))
    taps, last = m.backbone(torch.rand(1, 3, 64, 96))
    assert [tuple(taps[i].shape[1:]) for i in range(3)] == [(16, 32, 48), (40, 8, 12), (112, 4, 6)]
    assert tuple(last.shape[1:]) == (1280, 2, 3)


def test_vgg_taps_are_pre_relu_conv_outputs():
    torch.manual_seed(0)
    m = DFNet(SMALL).eval()
    x = torch.rand(1, 3, 32, 32)
    taps, _ = m.backbone(imagenet_normalize(x))
    f = m.backbone.features
    conv1_2 = f[2](f[1](f[0](imagenet_normalize(x))).clone())
    assert torch.allclose(taps[0], conv1_2)
    assert (taps[0] < 0).any()  # before the ReLU, and not modified in place by it
    assert tuple(taps[1].shape[-2:]) == (8, 8) and tuple(taps[2].shape[-2:]) == (2, 2)  # strides 4, 16


def test_predict_pose_and_extract_features_match_forward():
    torch.manual_seed(0)
    m = DFNet(SMALL).eval()
    x = torch.rand(3, 3, 32, 48)
    with torch.no_grad():
        out = m(x)
        assert torch.allclose(m.predict_pose(x), out.pose, atol=1e-6)
        feats = m.extract_features(x, (0, 1))
    assert torch.allclose(feats[0], out.features[0], atol=1e-6)
    assert torch.allclose(feats[1], out.features[1], atol=1e-6)


def test_weights_local_dfnet_state_dict_roundtrip(tmp_path):
    torch.manual_seed(1)
    src = DFNet(SMALL)
    torch.save(src.state_dict(), tmp_path / "w.pt")
    dst = build_dfnet(SMALL, str(tmp_path / "w.pt"))
    for k, v in src.state_dict().items():
        assert torch.equal(v, dst.state_dict()[k])


def test_weights_torchvision_style_backbone_file(tmp_path):
    torch.manual_seed(2)
    donor = DFNet(SMALL)
    state = {f"features.{k}": v for k, v in donor.backbone.features.state_dict().items()}
    state["classifier.0.weight"] = torch.zeros(3, 3)  # ignored
    torch.save(state, tmp_path / "tv.pth")
    m = build_dfnet(SMALL, str(tmp_path / "tv.pth"))
    assert torch.equal(m.backbone.features[0].weight, donor.backbone.features[0].weight)


def test_weights_bad_files(tmp_path):
    (tmp_path / "junk.pt").write_bytes(b"not a torch file")
    with pytest.raises(CheckpointError, match="junk.pt"):
        build_dfnet(SMALL, str(tmp_path / "junk.pt"))
    torch.save({"foo": torch.zeros(1)}, tmp_path / "other.pt")
    with pytest.raises(CheckpointError, match="other.pt"):
        build_dfnet(SMALL, str(tmp_path / "other.pt"))
    wide = DFNet(DFNetArch("vgg16", 0.25, 8, 16))
    torch.save(wide.state_dict(), tmp_path / "wide.pt")
    with pytest.raises(CheckpointError, match="wide.pt"):
        build_dfnet(SMALL, str(tmp_path / "wide.pt"))
    with pytest.raises(CheckpointError, match="not found"):
        build_dfnet(SMALL, str(tmp_path / "missing.pt"))


def _no_network(*args, **kwargs):
    raise urllib.error.URLError("network disabled in tests")


def test_imagenet_offline_uncached_names_the_file(tmp_path, monkeypatch):
    monkeypatch.setenv("TORCH_HOME", str(tmp_path))
    monkeypatch.setattr(torch.hub, "download_url_to_file", _no_network)
    with pytest.raises(ConfigError) as e:
        build_dfnet(DFNetArch("vgg16"), "imagenet")
    msg = str(e.value)
    assert "vgg16-397923af.pth" in msg and str(tmp_path / "hub" / "checkpoints" / "vgg16-397923af.pth") in msg
    with pytest.raises(ConfigError, match="width_mult"):
        build_dfnet(SMALL, "imagenet")


def test_imagenet_cached_file_is_used(tmp_path, monkeypatch):
    monkeypatch.setenv("TORCH_HOME", str(tmp_path))
    monkeypatch.setattr(torch.hub, "download_url_to_file", _no_network)
    torch.manual_seed(3)
    tv = efficientnet_b0()
    path = imagenet_cache_path("efficientnet_b0")
    path.parent.mkdir(parents=True)
    torch.save(tv.state_dict(), path)
    m = DFNet(DFNetArch("efficientnet_b0"))
    initialize_weights(m, "imagenet")
    assert torch.equal(m.backbone.features[0][0].weight, tv.features[0][0].weight)


def test_load_dfnet_from_run_folder(tmp_path):
    torch.manual_seed(4)
    m = DFNet(SMALL).eval()
    save_checkpoint(tmp_path / "model.pt", model_payload(m, epoch=3))
    loaded = load_dfnet(tmp_path, "cpu")
    assert loaded.arch == SMALL and not loaded.training
    x = torch.rand(2, 3, 32, 32)
    with torch.no_grad():
        assert torch.allclose(loaded.predict_pose(x), m.predict_pose(x))
    with pytest.raises(CheckpointError, match="no model.pt"):
        load_dfnet(tmp_path / "nothing", "cpu")


def test_vgg_uses_torchvision_initialisation():
    torch.manual_seed(0)
    conv = DFNet(DFNetArch("vgg16", 0.25, 8, 16)).backbone.features[28]  # conv5_3: 128 -> 128, 3x3
    expected = (2.0 / (128 * 9)) ** 0.5  # kaiming normal, fan_out, ReLU gain
    assert abs(conv.weight.std().item() / expected - 1) < 0.05
    assert torch.count_nonzero(conv.bias) == 0
