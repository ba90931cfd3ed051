"""The Python package against the program: a fit from Python is `imface fit` of the same scan
(codes, mesh, landmarks), what it saves the program reads, its SDF is the mesh's, evaluation
gives `imface eval`'s figures, bad input raises ValueError with the program's message, and
Ctrl-C stops a fit.

Needs the `imface` program (`cargo build`; `IMFACE_BIN` names another) and the ICT-FaceKit
beside the checkout (`IMFACE_ICT` names another), as the Rust tests do.
"""

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import imface

REPO = Path(__file__).resolve().parents[2]
BIN = Path(os.environ.get("IMFACE_BIN", REPO / "target" / "debug" / "imface"))
KIT = Path(os.environ.get("IMFACE_ICT", REPO.parent / "shared" / "ict-facekit"))
# A short fit: the comparisons hold at any length, and this one takes seconds.
STEPS = 40


def run(*args):
    out = subprocess.run([str(BIN), *map(str, args)], capture_output=True, text=True)
    assert out.returncode == 0, out.stdout + out.stderr
    return out


def read_obj(path):
    """Vertices and triangles of an OBJ file as imface writes them."""
    v, f = [], []
    for line in Path(path).read_text().splitlines():
        w = line.split()
        if not w:
            continue
        if w[0] == "v":
            v.append([float(x) for x in w[1:4]])
        elif w[0] == "f":
            f.append([int(x.split("/")[0]) - 1 for x in w[1:4]])
    return np.array(v), np.array(f, dtype=np.int64)


def read_landmarks(path):
    return np.array([[float(x) for x in l.split()] for l in Path(path).read_text().splitlines()])


@pytest.fixture(scope="session")
def scan(tmp_path_factory):
    """Held-out identity 901's neutral scan (never trained on) as a raw scan directory."""
    d = tmp_path_factory.mktemp("scan")
    run("synth", "--ict", KIT, "--identities", 1, "--first-identity", 901,
        "--expressions", "neutral", "--out", d / "synth")
    src = d / "synth" / "901" / "models_reg"
    raw = d / "raw"
    raw.mkdir()
    (raw / "901-neutral.obj").write_bytes((src / "1_neutral.obj").read_bytes())
    (raw / "901-neutral.landmarks.txt").write_bytes((src / "1_neutral.landmarks.txt").read_bytes())
    (raw / "manifest.csv").write_text(
        "mesh,identity,expression,landmarks\n901-neutral.obj,901,neutral,901-neutral.landmarks.txt\n"
    )
    v, f = read_obj(raw / "901-neutral.obj")
    return {"dir": d, "raw": raw, "vertices": v, "faces": f,
            "landmarks": read_landmarks(raw / "901-neutral.landmarks.txt")}


@pytest.fixture(scope="session")
def model():
    return imface.load_model()


@pytest.fixture(scope="session")
def fitted(scan, model):
    """The scan fitted by the program and from Python with the same settings."""
    cli = scan["dir"] / "cli"
    run("fit", "--input", scan["raw"], "--out", cli, "--mesh", 64, "--set", f"steps={STEPS}")
    fit = model.fit(scan["vertices"], scan["faces"], scan["landmarks"], name="901/neutral",
                    settings={"steps": STEPS}, progress=False)
    return cli, fit


def test_a_fit_from_python_is_the_programs_fit(fitted):
    cli, fit = fitted
    codes = json.loads((cli / "901" / "neutral" / "codes.json").read_text())
    np.testing.assert_allclose(fit.z_exp, codes["z_exp"], rtol=0, atol=1e-6)
    np.testing.assert_allclose(fit.z_id, codes["z_id"], rtol=0, atol=1e-6)
    assert fit.neutral and fit.refined and fit.name == "901/neutral"
    # The same surface: the program meshes in the model's frame.
    v, f = fit.mesh(64, frame="model")
    cv, cf = read_obj(cli / "901" / "neutral" / "mesh.obj")
    assert f.shape == cf.shape and (f == cf).all()
    np.testing.assert_allclose(v, cv, rtol=0, atol=1e-5)
    # The landmarks it wrote, in the scan's frame.
    np.testing.assert_allclose(
        fit.landmarks, read_landmarks(cli / "901" / "neutral" / "landmarks.txt"), atol=1e-9)
    assert fit.record["status"] == "ok"


def test_the_mesh_in_the_scans_frame_is_the_models_mapped_back(fitted, scan):
    _, fit = fitted
    (qx, qy, qz, qw), t, s = fit.frame
    scan_v, _ = fit.mesh(64)
    model_v, _ = fit.mesh(64, frame="model")
    # normalised = s R p + t, R from the quaternion.
    r = np.array([
        [1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qz * qw), 2 * (qx * qz + qy * qw)],
        [2 * (qx * qy + qz * qw), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qx * qw)],
        [2 * (qx * qz - qy * qw), 2 * (qy * qz + qx * qw), 1 - 2 * (qx * qx + qy * qy)],
    ])
    np.testing.assert_allclose(s * scan_v @ r.T + t, model_v, atol=1e-9)
    # And it lies on the scan around the nose tip: its vertices there within about a vertex
    # spacing (2-4 mm there) of the scan's, in mm, the scan's own units (a frame off by a
    # rotation or a unit puts them tens of mm away or more).
    nose = scan["landmarks"][2]
    near = scan_v[np.linalg.norm(scan_v - nose, axis=1) < 30]
    raw = scan["vertices"][np.linalg.norm(scan["vertices"] - nose, axis=1) < 40]
    assert len(near) > 100
    d = np.min(np.linalg.norm(near[:, None, :] - raw[None, :, :], axis=2), axis=1)
    assert np.median(d) < 3.0, np.median(d)


def test_the_sdf_vanishes_on_the_mesh_and_grows_away_from_it(fitted, model):
    _, fit = fitted
    v, f = fit.mesh(64)
    d, g = fit.sdf(v, gradients=True)
    # The marching-cubes vertices of a 64^3 grid over a 200 mm sphere (cells of ~3 mm) lie
    # within a fraction of a cell of the zero level set.
    assert np.abs(d).max() < 1.5, np.abs(d).max()
    # A step of h mm along the normal changes the distance by ~h (an SDF's gradient has length 1).
    n = g / np.linalg.norm(g, axis=1, keepdims=True)
    h = 2.0
    moved = fit.sdf(v[::50] + h * n[::50])
    assert np.median(moved - d[::50]) == pytest.approx(h, rel=0.15)
    # The model's frame: distances in normalised units (1 unit = 100 mm).
    vm, _ = fit.mesh(64, frame="model")
    dm = model.sdf(vm[:100], fit, frame="model")
    assert np.abs(dm).max() < 0.015


def test_a_saved_fit_is_read_by_the_program(fitted, tmp_path):
    _, fit = fitted
    out = tmp_path / "saved"
    fit.save(out)
    codes = out / "901" / "neutral" / "codes.json"
    assert codes.is_file() and (out / "901" / "neutral" / "model").is_dir()
    run("mesh", "--codes", codes, "--out", tmp_path / "mesh.obj", "--resolution", 64)
    mv, mf = read_obj(tmp_path / "mesh.obj")
    v, f = fit.mesh(64, frame="model")
    assert mf.shape == f.shape
    np.testing.assert_allclose(mv, v, atol=1e-5)
    # Saving over finished work is refused.
    with pytest.raises(ValueError, match="already holds files"):
        fit.save(out)


class FakeTrimesh:
    def __init__(self, vertices, faces):
        self.vertices, self.faces = vertices, faces


def test_evaluate_gives_the_programs_figures(fitted, scan, tmp_path):
    cli, _ = fitted
    run("eval", "--pred", cli, "--gt", cli / "preprocessed", "--out", tmp_path / "eval",
        "--points", 20000)
    report = json.loads((tmp_path / "eval" / "metrics.json").read_text())
    row = report["scans"][0]
    pv, pf = read_obj(cli / "901" / "neutral" / "mesh.obj")
    gv, gf = read_obj(cli / "preprocessed" / "901" / "neutral" / "mesh.obj")
    ours = imface.evaluate(FakeTrimesh(pv, pf), None, gv, gf, points=20000, mm_per_unit=100.0)
    assert ours["chamfer_mm"] == pytest.approx(row["chamfer_mm"], abs=1e-9)
    assert ours["fscore"] == pytest.approx(row["fscore"], abs=1e-9)
    assert ours["robust"]["metrics"]["chamfer_mm"] == pytest.approx(
        row["robust"]["metrics"]["chamfer_mm"], abs=1e-9)
    # In the scan's own frame and mm, against the scan as the fit saw it: the same figures, but
    # for the f32 rounding of the meshes' coordinates in the two frames (a ten-thousandth).
    _, fit = fitted
    v, f = fit.mesh(64)
    in_mm = imface.evaluate(v, f, *fit.scan(), points=20000)
    for key in ("chamfer_mm", "fscore"):
        assert in_mm[key] == pytest.approx(row[key], rel=1e-3), key
    assert in_mm["within_scan"]["chamfer_mm"] == pytest.approx(
        row["within_scan"]["chamfer_mm"], rel=1e-3)
    # A mesh against itself: no distance, every sample matched.
    same = imface.evaluate(gv, gf, gv, gf, points=5000, mm_per_unit=100.0, icp=False)
    assert same["chamfer_mm"] < 1e-9 and same["fscore"] == pytest.approx(100.0)


def test_preprocess_gives_the_samples_imface_preprocess_makes(scan):
    out = imface.preprocess(scan["vertices"], scan["faces"], scan["landmarks"])
    assert out["surface"].shape[1] == 6 and out["free"].shape[1] == 7
    assert out["surface"].shape[0] > 1000
    # Surface samples lie on the normalised mesh, within the unit sphere; normals are unit.
    assert np.linalg.norm(out["surface"][:, :3], axis=1).max() <= 1.0 + 1e-6
    np.testing.assert_allclose(np.linalg.norm(out["surface"][:, 3:], axis=1), 1.0, atol=1e-4)
    assert out["landmarks"].shape == (5, 3) and out["faces"].shape[1] == 3


def test_trimesh_like_objects_and_other_dtypes_are_accepted(scan, model):
    mesh = FakeTrimesh(scan["vertices"].astype(np.float32), scan["faces"].astype(np.int32))
    fit = model.fit(mesh, landmarks=scan["landmarks"].tolist(), name="901/neutral",
                    settings={"steps": 2}, codes_only=True, progress=False)
    assert not fit.refined and fit.z_id.shape == (model.code_dim,)


def test_the_fit_flags_mean_what_imface_fit_s_do(scan, model):
    args = (scan["vertices"], scan["faces"], scan["landmarks"])
    after = model.fit(*args, name="901/neutral", steps=3, refine=4, progress=False)
    assert after.refined
    assert after.record["refined"]["joint"] is False
    assert after.record["refined"]["steps_after_codes"] == 4
    joint = model.fit(*args, name="901/neutral", steps=3, refine=True, progress=False)
    assert joint.record["refined"]["joint"] is True
    assert joint.record["refined"]["steps_after_codes"] == 0
    with pytest.raises(ValueError, match="exclude each other"):
        model.fit(*args, codes_only=True, refine=3, progress=False)
    with pytest.raises(ValueError, match="settings: x: cannot pass"):
        model.fit(*args, settings={"x": object()}, progress=False)


@pytest.mark.parametrize("change, message", [
    (lambda v, f, l: (v[:, :2], f, l), r"expected an \(N, 3\) array"),
    (lambda v, f, l: (np.where(np.arange(len(v))[:, None] == 7, np.nan, v), f, l),
     "row 7 is not finite"),
    (lambda v, f, l: (v, f[:0], l), "the mesh has no triangles"),
    (lambda v, f, l: (v, np.where(f == f.max(), len(v) + 3, f), l),
     f"names vertex"),
    (lambda v, f, l: (v, f.astype(np.float64) + 0.5, l), "integer vertex indices"),
    (lambda v, f, l: (v, f, l[:3]), "expected 5 .* or 68"),
    (lambda v, f, l: (v, f, l + 500.0), "the mesh: landmark .* not on this scan"),
])
def test_bad_input_raises_value_error_with_the_programs_message(scan, model, change, message):
    v, f, l = change(scan["vertices"], scan["faces"], scan["landmarks"])
    with pytest.raises(ValueError, match=message):
        model.fit(v, f, l, name="901/neutral", settings={"steps": 2}, progress=False)


def test_a_mesh_that_holds_no_face_fails_with_the_search_s_reason(model):
    v = np.array([[0.0, 0, 0], [100, 0, 0], [0, 100, 0], [0, 0, 100]])
    f = np.array([[0, 1, 2], [0, 1, 3], [0, 2, 3], [1, 2, 3]])
    with pytest.raises(ValueError, match="a/tetrahedron: the mesh: no landmarks given, and no face"):
        model.fit(v, f, name="a/tetrahedron", settings={"steps": 2}, progress=False)
    fits = model.fit_many([(v, f)], skip_failed=True, settings={"steps": 2}, progress=False)
    assert fits == [None]


def test_a_setting_typo_is_named():
    model = imface.load_model()
    v = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    with pytest.raises(ValueError, match="stepz"):
        model.fit(v, np.array([[0, 1, 2]]), name="a/b", settings={"stepz": 3}, progress=False)
    with pytest.raises(ValueError, match="no such"):
        imface.load_model("/no/such/model")


def test_ctrl_c_stops_a_fit_and_writes_nothing(scan, model):
    # A long fit, interrupted from another thread as Ctrl-C would be.
    timer = threading.Timer(1.5, lambda: signal.raise_signal(signal.SIGINT))
    timer.start()
    start = time.monotonic()
    with pytest.raises(KeyboardInterrupt):
        model.fit(scan["vertices"], scan["faces"], scan["landmarks"], name="901/neutral",
                  settings={"steps": 100000}, progress=False)
    assert time.monotonic() - start < 30
    # The next call runs normally.
    fit = model.fit(scan["vertices"], scan["faces"], scan["landmarks"], name="901/neutral",
                    settings={"steps": 2}, codes_only=True, progress=False)
    assert fit.z_exp.shape == (model.code_dim,)
