"""The network: export equivalence, overfitting a tiny dataset, checkpoints, metrics."""

import copy
import math
from dataclasses import replace

import numpy as np
import pytest
import torch

from npfield_wb import InputError
from npfield_wb.learning.dataset import DatasetConfig
from npfield_wb.learning.evaluation import metrics
from npfield_wb.learning.generation import generate_dataset
from npfield_wb.learning.train_config import TrainConfig
from npfield_wb.learning.training import _batch, load_grouped, losses, train
from npfield_wb.potential import PotentialConfig
from npfield_wb.potential.checkpoint import load_model, save_checkpoint
from npfield_wb.potential.head import head_value_and_gradient, head_weights
from npfield_wb.potential.model import NPFieldModel
from npfield_wb.potential.model_config import ModelConfig
from npfield_wb.potential.npfield import NPField
from npfield_wb.potential.npfunction_casadi import (
    evaluate,
    npfunction_casadi,
    npfunction_gradient_casadi,
)

TINY = ModelConfig(
    map_channels=(4, 8, 8),
    map_embedding=16,
    attention=True,
    footprint_channels=(4, 4, 8),
    footprint_embedding=8,
    pose_embedding=16,
    first_hidden=24,
    hidden=(16,),
)


@pytest.fixture(scope="module")
def tiny_dataset(tmp_path_factory):
    folder = tmp_path_factory.mktemp("tiny-dataset")
    config = DatasetConfig(
        shards=3,
        maps_per_shard=1,
        windows_per_map=2,
        arms_per_shard=3,
        arms_per_window=2,
        poses_per_arm=32,
    )
    generate_dataset(config, folder, workers=1)
    return folder


def scene(model, rng):
    torch.manual_seed(int(rng.integers(1000)))
    maps = torch.rand(1, 50, 50) > 0.7
    footprints = torch.rand(1, 50, 50) > 0.8
    with torch.no_grad():
        _, bias = model.encode(maps, footprints)
    return bias[0]


@pytest.mark.parametrize("config", [TINY, ModelConfig()])
def test_casadi_and_numpy_heads_match_torch(config):
    torch.manual_seed(0)
    model = NPFieldModel(config).double().eval()
    rng = np.random.default_rng(0)
    weights = head_weights(model)
    function = npfunction_casadi(weights, scale=15 * math.pi)
    with_grad = npfunction_gradient_casadi(function)
    for _ in range(5):
        bias = scene(model, rng).double()
        pose = torch.tensor(
            rng.uniform([-2.5, -2.5, -np.pi], [2.5, 2.5, np.pi]), requires_grad=True
        )
        value = model.npfunction.head(pose[None], bias[None])[0] * 15 * math.pi
        (grad,) = torch.autograd.grad(value, pose)
        J, dJ = with_grad(pose.detach().numpy(), bias.numpy())
        np.testing.assert_allclose(float(J), value.item(), rtol=1e-5, atol=1e-9)
        np.testing.assert_allclose(np.asarray(dJ).ravel(), grad.numpy(), rtol=1e-5, atol=1e-8)
        nv, ng = head_value_and_gradient(weights, pose.detach().numpy()[None], bias.numpy())
        np.testing.assert_allclose(nv[0] * 15 * math.pi, value.item(), rtol=1e-9)
        np.testing.assert_allclose(ng[0] * 15 * math.pi, grad.numpy(), rtol=1e-7, atol=1e-10)
    poses = rng.uniform(-2, 2, (7, 3))
    mapped = evaluate(function, poses, bias.numpy())
    single = [float(function(p, bias.numpy())) for p in poses]
    np.testing.assert_allclose(mapped, single, rtol=1e-12)


def test_exported_function_compiles_to_c_and_agrees(tmp_path):
    import shutil
    import subprocess

    import casadi as ca

    compiler = shutil.which("cc") or shutil.which("gcc")
    if compiler is None:
        pytest.skip("no C compiler on this machine")
    model = NPFieldModel(TINY).double().eval()
    function = npfunction_gradient_casadi(npfunction_casadi(head_weights(model)))
    generator = ca.CodeGenerator("npfunction_gen.c")
    generator.add(function)
    generator.generate(str(tmp_path) + "/")
    library = tmp_path / "npfunction_gen.so"
    subprocess.run(
        [
            compiler,
            "-O2",
            "-shared",
            "-fPIC",
            str(tmp_path / "npfunction_gen.c"),
            "-o",
            str(library),
        ],
        check=True,
    )
    compiled = ca.external(function.name(), str(library))
    rng = np.random.default_rng(1)
    bias = rng.normal(size=TINY.first_hidden)
    for pose in rng.uniform(-2, 2, (5, 3)):
        for a, b in zip(function(pose, bias), compiled(pose, bias), strict=True):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-12)


def test_tiny_model_overfits_a_tiny_dataset(tiny_dataset):
    torch.manual_seed(0)
    data, _, _ = load_grouped(tiny_dataset)
    groups = np.arange(4)
    config = TrainConfig(model=TINY, gradient_weight=0.0, reconstruction_weight=0.0)
    model = NPFieldModel(TINY)
    optimiser = torch.optim.Adam(model.parameters(), 3e-3)
    batch = _batch(data, groups, "cpu")
    model.eval()  # batch statistics of 4 windows would make the first loss meaningless
    with torch.no_grad():
        first = float(losses(model, batch, config, with_gradient=False)["value"])
    model.train()
    for _ in range(600):
        loss = losses(model, batch, config, with_gradient=False)["value"]
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
    model.eval()
    with torch.no_grad():
        last = float(losses(model, batch, config, with_gradient=False)["value"])
    assert last < first / 10


def test_train_writes_resumable_checkpoints(tiny_dataset, tmp_path):
    config = TrainConfig(epochs=2, model=TINY, groups_per_batch=4, validation_fraction=0.34)
    result = train(tiny_dataset, tmp_path, config)
    assert len(result["history"]) == 2
    assert result["history"][0]["validation"]["value"] > 0
    with pytest.raises(InputError, match="--resume"):
        train(tiny_dataset, tmp_path, config)
    longer = TrainConfig(epochs=3, model=TINY, groups_per_batch=4, validation_fraction=0.34)
    resumed = train(tiny_dataset, tmp_path, longer, resume=True)
    assert [h["epoch"] for h in resumed["history"]] == [0, 1, 2]
    other = TrainConfig(epochs=3, model=ModelConfig(), groups_per_batch=4)
    with pytest.raises(InputError, match="another architecture"):
        train(tiny_dataset, tmp_path, other, resume=True)
    # Before, a changed rate or seed was taken, and last.pt then recorded settings that did
    # not make it; fewer epochs than trained did nothing without a word.
    faster = replace(longer, learning_rate=0.5, seed=7)
    with pytest.raises(InputError, match=r"learning_rate 0.002 \(given 0.5\), seed 0 \(given 7\)"):
        train(tiny_dataset, tmp_path, faster, resume=True)
    with pytest.raises(InputError, match="has trained 3 epochs already, more than the 2"):
        train(tiny_dataset, tmp_path, replace(longer, epochs=2), resume=True)
    assert TrainConfig.from_dict(longer.to_dict()) == longer
    model, potential, payload = load_model(tmp_path / "best.pt")
    assert model.config == TINY and potential.w1 == 15.0
    assert payload["dataset"]["config_hash"]


def test_training_is_deterministic_with_a_seed(tiny_dataset, tmp_path):
    config = TrainConfig(epochs=1, model=TINY, groups_per_batch=4, validation_fraction=0.34)
    a = train(tiny_dataset, tmp_path / "a", config)["history"][0]["validation"]
    b = train(tiny_dataset, tmp_path / "b", config)["history"][0]["validation"]
    assert a == b


def test_mismatched_checkpoints_are_refused(tmp_path):
    model = NPFieldModel(TINY)
    path = save_checkpoint(tmp_path / "m.pt", model, PotentialConfig())
    with pytest.raises(InputError, match=r"0\.1 m cells, not 0\.02 m"):
        load_model(path, resolution=0.02)
    with pytest.raises(InputError, match="50x50 images, not 256x256"):
        load_model(path, image_size=256)
    broken = tmp_path / "broken.pt"
    broken.write_bytes(b"not a checkpoint")
    with pytest.raises(InputError, match="not a readable checkpoint"):
        NPField(broken)
    with pytest.raises(InputError, match="no such checkpoint"):
        NPField(tmp_path / "missing.pt")


def test_hand_edited_checkpoints_are_refused_by_name(tmp_path):
    good = torch.load(
        save_checkpoint(tmp_path / "m.pt", NPFieldModel(TINY), PotentialConfig()),
        weights_only=False,
    )

    def poisoned(payload):
        for tensor in payload["state_dict"].values():
            if tensor.is_floating_point():
                tensor.fill_(float("nan"))

    edits = [
        (lambda p: p.update(state_dict=None), "'state_dict' is missing or not a mapping"),
        (lambda p: p.pop("model_config"), "'model_config' is missing"),
        (lambda p: p.update(potential_config="garbage"), "'potential_config' is missing"),
        (lambda p: p["model_config"].update(image_size=-5), "image_size must be an integer"),
        (lambda p: p["model_config"].update(resolution=float("nan")), "resolution must be"),
        (poisoned, "holds NaN or infinite values"),
    ]
    for k, (edit, needle) in enumerate(edits):
        payload = copy.deepcopy(good)
        edit(payload)
        path = tmp_path / f"edited{k}.pt"
        torch.save(payload, path)
        with pytest.raises(InputError, match=needle):
            load_model(path)


def test_training_refuses_a_dataset_of_another_resolution(tiny_dataset, tmp_path):
    config = TrainConfig(epochs=1, model=ModelConfig(resolution=0.02, image_size=256))
    with pytest.raises(InputError, match=r"dataset is 50x50 at 0\.1 m"):
        train(tiny_dataset, tmp_path, config)


def test_metrics_on_a_known_case():
    config = PotentialConfig()
    # Four colliding poses (d <= 0), four clear ones (d >= 2s), two in between (left out).
    distance = np.array([-0.1, 0.0, -0.05, -0.2, 0.3, 0.5, 0.25, 1.0, 0.12, 0.15])
    unsafe, safe = config.unsafe_threshold + 1.0, 1.0
    potential = np.array([unsafe, unsafe, unsafe, safe, safe, safe, unsafe, safe, unsafe, safe])
    gradient = np.zeros((10, 3))
    gradient[:, 0] = 1.0
    ascent = np.full((10, 2), np.nan)
    ascent[8] = [1.0, 0.0]  # same direction: cosine 1
    ascent[9] = [0.0, 1.0]  # orthogonal: cosine 0
    m = metrics(potential, gradient, distance, ascent, config)
    # TP = 3, FN = 1, FP = 1 (the pose at 0.25 m), TN = 3.
    assert m["collision_recall"] == pytest.approx(0.75)
    assert m["collision_precision"] == pytest.approx(0.75)
    assert m["collision_f1"] == pytest.approx(0.75)
    assert m["false_alarm_rate"] == pytest.approx(0.25)
    assert m["grad_cosine"] == pytest.approx(0.5)
    assert m["positives"] == 4 and m["negatives"] == 4 and m["samples"] == 10
    exact = config.potential(distance)
    assert m["mae"] == pytest.approx(np.mean(np.abs(potential - exact)))


def test_a_model_is_queried_with_the_footprint_raster_its_dataset_used(robot, tmp_path):
    from npfield_wb.footprint import sample_arm_configurations
    from npfield_wb.footprint.images import FootprintImages
    from npfield_wb.mpc.npfield_provider import NPFieldProvider

    assert NPField().footprint_raster == "overlap"  # the shipped model's
    # A model trained on the other raster is queried with that one, not the default.
    path = save_checkpoint(
        tmp_path / "m.pt", NPFieldModel(TINY), PotentialConfig(footprint_raster="centre")
    )
    npfield = NPField(path)
    assert npfield.footprint_raster == "centre"
    # A record made before the setting existed was made with the centre raster.
    before = {k: v for k, v in PotentialConfig().to_dict().items() if k != "footprint_raster"}
    assert PotentialConfig.from_dict(before).footprint_raster == "centre"
    q = sample_arm_configurations(robot, 1, np.random.default_rng(2))[0]
    footprint = robot.footprint(q)
    image = npfield.footprint_image(footprint)
    np.testing.assert_array_equal(image, footprint.image(0.1, 50, "centre"))
    assert image.sum() < footprint.image(0.1, 50, "overlap").sum()
    # The MPC's provider encodes the images the model was trained on.
    provider = NPFieldProvider(npfield, robot)
    assert isinstance(provider.footprints, FootprintImages)
    np.testing.assert_array_equal(provider.footprints(q), image)
