"""The exported field (CasADi file, generated C, ONNX) against torch."""

import json
import shutil
import subprocess

import casadi as ca
import numpy as np
import pytest
import torch

from npfield_wb.potential.field_export import export_field
from npfield_wb.potential.npfield import NPField


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    npfield = NPField()
    out = tmp_path_factory.mktemp("export")
    return npfield, out, export_field(npfield, out)


def torch_reference(npfield, poses, biases):
    """J and dJ/dpose by torch's autograd, in float64, potential units."""
    f = npfield.model.npfunction
    reference = type(f)(npfield.config).double()
    reference.load_state_dict({k: v.double() for k, v in f.state_dict().items()})
    pose = torch.tensor(poses, dtype=torch.float64, requires_grad=True)
    value = reference.head(pose, torch.tensor(biases, dtype=torch.float64)) * npfield.scale
    (gradient,) = torch.autograd.grad(value.sum(), pose)
    return value.detach().numpy(), gradient.numpy()


def random_inputs(npfield, n=16, seed=0):
    rng = np.random.default_rng(seed)
    half = npfield.image_size * npfield.resolution / 2
    poses = np.column_stack([rng.uniform(-half, half, (n, 2)), rng.uniform(-np.pi, np.pi, n)])
    windows = rng.random((n, npfield.image_size, npfield.image_size)) < 0.2
    footprints = rng.random((n, npfield.image_size, npfield.image_size)) < 0.1
    return poses, npfield.encode(windows, footprints), windows, footprints


def test_the_casadi_file_agrees_with_torch(exported):
    npfield, _out, files = exported
    function = ca.Function.load(files["casadi"])
    poses, biases, _, _ = random_inputs(npfield)
    value, gradient = torch_reference(npfield, poses, biases)
    for k in range(len(poses)):
        j, dj = function(poses[k], biases[k])
        assert abs(float(j) - value[k]) < 1e-5
        assert np.allclose(np.asarray(dj).ravel(), gradient[k], atol=1e-5)


@pytest.mark.skipif(shutil.which("cc") is None, reason="no C compiler")
def test_the_generated_c_compiles_and_agrees_with_torch(exported):
    npfield, out, files = exported
    subprocess.run(["sh", files["build"]], check=True, capture_output=True, timeout=600)
    poses, biases, _, _ = random_inputs(npfield, n=3, seed=1)
    value, gradient = torch_reference(npfield, poses, biases)
    for k in range(len(poses)):
        args = [f"{v:.17g}" for v in (*poses[k], *biases[k])]
        run = subprocess.run(
            [str(out / "example"), *args], check=True, capture_output=True, text=True
        )
        j, *dj = (float(v) for v in run.stdout.split())
        assert abs(j - value[k]) < 1e-5 and np.allclose(dj, gradient[k], atol=1e-5)


def test_the_onnx_models_agree_with_torch(exported):
    onnxruntime = pytest.importorskip("onnxruntime")
    npfield, _out, files = exported
    poses, biases, windows, footprints = random_inputs(npfield, n=5, seed=2)

    def session(role):
        return onnxruntime.InferenceSession(files[role], providers=["CPUExecutionProvider"])

    images = {"map": windows[:, None].astype(np.float32)}
    (m,) = session("map_encoder").run(None, images)
    (f,) = session("footprint_encoder").run(
        None, {"footprint": footprints[:, None].astype(np.float32)}
    )
    (bias,) = session("scene_bias").run(None, {"m": m, "f": f})
    assert np.allclose(bias, biases, atol=1e-5)  # the encoders as torch runs them
    j, dj = session("head").run(None, {"pose": poses.astype(np.float32), "bias": bias})
    value, gradient = torch_reference(npfield, poses, bias.astype(np.float64))
    # float32 throughout, in potential units (up to w1 pi = 47)
    assert np.allclose(j, value, atol=1e-5 * npfield.scale)
    assert np.allclose(dj, gradient, atol=1e-5 * npfield.scale)


def test_the_description_names_every_file(exported):
    npfield, out, _files = exported
    description = json.loads((out / "field.json").read_text())
    assert description["window"]["cells"] == npfield.image_size
    assert description["scale"] == pytest.approx(npfield.scale)
    for name in description["files"].values():
        assert (out / name).is_file()


def test_the_readme_example_runs_on_the_exported_files(exported):
    import re
    from pathlib import Path

    _, out, _ = exported
    readme = (Path(__file__).parent.parent / "README.md").read_text()
    section = readme[readme.index("## Export the field") :]
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    code = code.replace("out/field", str(out))
    scope = {}
    exec(compile(code, "README.md", "exec"), scope)
    assert np.isfinite(float(scope["J"])) and np.asarray(scope["dJ"]).shape == (3, 1)
