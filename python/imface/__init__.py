"""imface from Python: fit face scans with ImFace, mesh the fitted faces, query their signed
distances and evaluate reconstructions, on numpy arrays, in-process.

The work is done by the same Rust code as the ``imface`` program (``imface._imface``): a fit
here is ``imface fit`` of the same scan, and ``Fit.save`` writes what ``imface fit`` writes.

    import imface
    model = imface.load_model()                      # the shipped ict-v5
    fit = model.fit(vertices, faces, landmarks)      # mm; landmarks (5, 3), (68, 3) or None
    v, f = fit.mesh(256)                             # the fitted face, in the scan's frame
    print(imface.evaluate(v, f, *fit.scan()))        # imface eval's figures, against the scan as fitted

Meshes are numpy arrays (``(V, 3)`` float vertices in millimetres, ``(F, 3)`` int faces) or
anything with ``.vertices`` and ``.faces`` (a ``trimesh.Trimesh``). Long calls release the
interpreter, show a tqdm bar where tqdm is installed, and stop on Ctrl-C (``KeyboardInterrupt``;
nothing half written). Bad input raises ``ValueError`` with the message the program gives.
"""

from __future__ import annotations

import json
import os
from typing import Any, Iterable, Mapping, Optional, Sequence, Tuple, Union

import numpy as np

from . import _imface

__all__ = [
    "Fit",
    "Model",
    "available_models",
    "evaluate",
    "load_model",
    "preprocess",
]


def _rows(a: Any, what: str, cols: int = 3) -> np.ndarray:
    """``a`` as a contiguous ``(N, cols)`` float64 array."""
    try:
        arr = np.asarray(a, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{what}: not an array of numbers ({e})") from None
    if arr.ndim != 2 or arr.shape[1] != cols:
        raise ValueError(f"{what}: expected an (N, {cols}) array, got shape {arr.shape}")
    return np.ascontiguousarray(arr)


def _indices(a: Any, what: str) -> np.ndarray:
    """``a`` as a contiguous ``(F, 3)`` int64 array of vertex indices."""
    arr = np.asarray(a)
    if arr.dtype.kind == "f":
        if not np.all(np.isfinite(arr)) or not np.all(arr == np.round(arr)):
            raise ValueError(f"{what}: expected integer vertex indices, got {arr.dtype} values")
    elif arr.dtype.kind not in "iu":
        raise ValueError(f"{what}: expected integer vertex indices, got dtype {arr.dtype}")
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(
            f"{what}: expected an (F, 3) array of vertex indices (triangles), got shape {arr.shape}"
        )
    return np.ascontiguousarray(arr.astype(np.int64))


def _mesh(vertices: Any, faces: Any, what: str) -> Tuple[np.ndarray, np.ndarray]:
    """Vertices and faces from two arrays, or from one object with ``.vertices`` and ``.faces``."""
    if faces is None:
        if hasattr(vertices, "vertices") and hasattr(vertices, "faces"):
            vertices, faces = vertices.vertices, vertices.faces
        else:
            raise ValueError(
                f"{what}: expected vertices and faces arrays, or an object with .vertices and "
                ".faces (a trimesh.Trimesh)"
            )
    return _rows(vertices, f"{what} vertices"), _indices(faces, f"{what} faces")


def _toml_value(value: Any, key: str) -> str:
    """A setting's value as TOML, as ``imface fit --set key=value`` takes it."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float, np.integer, np.floating)):
        return repr(value.item() if isinstance(value, np.generic) else value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v, key) for v in value) + "]"
    raise ValueError(f"settings: {key}: cannot pass a {type(value).__name__} as a setting")


def _overrides(
    steps: Optional[int],
    codes_only: bool,
    refine: Union[None, bool, int],
    settings: Optional[Mapping[str, Any]],
) -> list:
    """The ``--set`` overrides that ``imface fit`` makes of the same flags, in its order."""
    if codes_only and refine not in (None, False, 0):
        raise ValueError("codes_only and refine exclude each other")
    out = []
    if codes_only or refine is False or refine == 0 and not isinstance(refine, bool):
        out += ["refine.joint=false", "refine.steps=0"]
    elif isinstance(refine, int) and not isinstance(refine, bool):
        if refine < 0:
            raise ValueError(f"refine: a number of steps >= 0, not {refine}")
        out.append("refine.joint=false")
    for key, value in (settings or {}).items():
        out.append(f"{key}={_toml_value(value, key)}")
    if steps is not None:
        out.append(f"steps={int(steps)}")
    if refine is True:
        out.append("refine.joint=true")
    elif isinstance(refine, int) and not isinstance(refine, bool) and refine > 0:
        out.append(f"refine.steps={refine}")
    return out


class _Bar:
    """A tqdm bar where tqdm is installed and progress is wanted; otherwise nothing."""

    def __init__(self, wanted: bool, desc: str):
        self.bar = None
        if wanted:
            try:
                from tqdm.auto import tqdm
            except ImportError:
                return
            self.bar = tqdm(total=0, desc=desc, unit="step")

    def __call__(self, done: int, total: int) -> None:
        if self.bar is not None:
            self.bar.total = total
            self.bar.n = done
            self.bar.refresh()

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


class Fit:
    """A fitted scan: its codes, landmarks and frame, the network its codes belong to (refined
    on the scan by default), and what ``imface fit`` wrote for it."""

    def __init__(self, native: "_imface.Fit"):
        self._native = native

    @property
    def name(self) -> str:
        """``<identity>/<expression>``."""
        return self._native.name

    @property
    def z_exp(self) -> np.ndarray:
        """The expression code."""
        return self._native.z_exp

    @property
    def z_id(self) -> np.ndarray:
        """The identity code."""
        return self._native.z_id

    @property
    def codes(self) -> np.ndarray:
        """z_exp and z_id, one after the other."""
        return np.concatenate([self.z_exp, self.z_id])

    @property
    def neutral(self) -> bool:
        """Whether the scan was fitted as a neutral one."""
        return self._native.neutral

    @property
    def landmarks(self) -> np.ndarray:
        """The fit's five landmarks, ``(5, 3)``, in the scan's frame and units."""
        return self._native.landmarks

    @property
    def frame(self) -> Tuple[Tuple[float, ...], Tuple[float, ...], float]:
        """The scan's frame to the model's normalised one: (rotation quaternion x y z w,
        translation, scale), normalised = scale * R p + t."""
        return self._native.frame

    @property
    def refined(self) -> bool:
        """Whether the codes belong to a network refined on this scan (the default fit)."""
        return self._native.refined

    @property
    def record(self) -> dict:
        """The scan's ``fit.json``: losses, terms, refinement, landmarks."""
        return json.loads(self._native.record_json)

    def mesh(self, resolution: int = 256, frame: str = "scan") -> Tuple[np.ndarray, np.ndarray]:
        """The fitted face's surface ``(vertices, faces)`` by sparse marching cubes at
        ``resolution``: in the scan's frame and units, or with ``frame="model"`` in the model's
        normalised frame (where ``imface fit --mesh`` writes its meshes)."""
        return self._native.mesh(int(resolution), frame)

    def scan(self, frame: str = "scan") -> Tuple[np.ndarray, np.ndarray]:
        """The scan as the fit saw it, ``(vertices, faces)``: aligned, cropped and
        re-triangulated by the preprocessing (what ``imface eval`` measures a fit against), in
        the scan's frame and units or with ``frame="model"`` the model's normalised frame."""
        return self._native.scan(frame)

    def sdf(self, points: Any, gradients: bool = False, frame: str = "scan"):
        """The signed distance at ``points`` ``(N, 3)`` (and with ``gradients`` its gradient,
        ``(N, 3)``), in the scan's frame and units or the model's normalised frame."""
        d, g = self._native.sdf(_rows(points, "points"), bool(gradients), frame)
        return (d, g) if gradients else d

    def save(self, directory: Union[str, os.PathLike]) -> None:
        """Writes what ``imface fit`` writes for this scan into ``directory`` (new or empty),
        so that ``imface mesh``, ``edit`` and ``correspond`` read it."""
        self._native.save(os.fspath(directory))

    def __repr__(self) -> str:
        return repr(self._native)


ScanLike = Union[Mapping[str, Any], Sequence[Any], Any]


class Model:
    """A trained ImFace model (``load_model``)."""

    def __init__(self, native: "_imface.Model"):
        self._native = native

    @property
    def path(self) -> str:
        """The model's directory."""
        return os.fspath(self._native.path)

    @property
    def fingerprint(self) -> str:
        """The fingerprint of its weights."""
        return self._native.fingerprint

    @property
    def code_dim(self) -> int:
        """Entries of each code."""
        return self._native.code_dim

    def fit(
        self,
        vertices: Any,
        faces: Any = None,
        landmarks: Any = None,
        *,
        name: str = "scan/face",
        steps: Optional[int] = None,
        codes_only: bool = False,
        refine: Union[None, bool, int] = None,
        settings: Optional[Mapping[str, Any]] = None,
        progress: bool = True,
    ) -> Fit:
        """Fits one raw scan as ``imface fit`` does: ``vertices`` in mm and ``faces`` (or a
        mesh object), its 5 or 68 ``landmarks`` (without them the face is found in any pose and
        unit). ``name`` is ``<identity>/<expression>`` (an expression ``neutral`` is fitted as
        a neutral scan); ``steps``, ``codes_only`` and ``refine`` are ``imface fit``'s
        ``--steps``, ``--codes-only`` and ``--refine`` (``True``: joint, a number: steps after
        the codes), ``settings`` its ``--set key=value`` pairs. Raises ``ValueError`` with the
        reason when the scan cannot be fitted."""
        scan = {"vertices": vertices, "faces": faces, "landmarks": landmarks, "name": name}
        (fit,) = self.fit_many(
            [scan],
            steps=steps,
            codes_only=codes_only,
            refine=refine,
            settings=settings,
            progress=progress,
        )
        return fit

    def fit_many(
        self,
        scans: Iterable[ScanLike],
        *,
        steps: Optional[int] = None,
        codes_only: bool = False,
        refine: Union[None, bool, int] = None,
        settings: Optional[Mapping[str, Any]] = None,
        progress: bool = True,
        skip_failed: bool = False,
    ) -> list:
        """Fits several scans together (in groups, as ``imface fit`` fits a directory). Each
        scan is a dict (``vertices``, ``faces``, optional ``landmarks`` and ``name``), a tuple
        ``(vertices, faces[, landmarks])`` or a mesh object; unnamed scans are ``scan<k>/face``.
        A scan that fails raises ``ValueError`` naming it and why, unless ``skip_failed``,
        which puts ``None`` in its place."""
        arrays = []
        for k, s in enumerate(scans):
            if isinstance(s, Mapping):
                v, f, l, n = s.get("vertices"), s.get("faces"), s.get("landmarks"), s.get("name")
            elif isinstance(s, (tuple, list)):
                if len(s) not in (2, 3):
                    raise ValueError(
                        f"scan {k}: expected (vertices, faces) or (vertices, faces, landmarks)"
                    )
                v, f, l, n = s[0], s[1], s[2] if len(s) == 3 else None, None
            else:
                v, f, l, n = s, None, None, None
            name = n if n is not None else f"scan{k}/face"
            v, f = _mesh(v, f, name)
            l = None if l is None else _rows(l, f"{name} landmarks")
            arrays.append((str(name), v, f, l))
        if not arrays:
            return []
        bar = _Bar(progress, "fit")
        try:
            results = self._native._fit(
                arrays, _overrides(steps, codes_only, refine, settings), bar
            )
        finally:
            bar.close()
        failed = [(n, e) for n, fit, e in results if fit is None]
        if failed and not skip_failed:
            raise ValueError("; ".join(f"{n}: {e}" for n, e in failed))
        return [None if fit is None else Fit(fit) for _, fit, _ in results]

    def sdf(
        self,
        points: Any,
        fit_or_codes: Union[Fit, Tuple[Any, Any]],
        gradients: bool = False,
        frame: Optional[str] = None,
    ):
        """The signed distance of a face at ``points`` ``(N, 3)`` (and with ``gradients`` its
        gradient): of a ``Fit`` (through its own network; in the scan's frame unless
        ``frame="model"``), or of codes ``(z_exp, z_id)`` on this network in the model's
        normalised frame."""
        if isinstance(fit_or_codes, Fit):
            return fit_or_codes.sdf(points, gradients, frame or "scan")
        if frame not in (None, "model"):
            raise ValueError("codes have no scan frame: their SDF is in the model's frame")
        try:
            z_exp, z_id = fit_or_codes
        except (TypeError, ValueError):
            raise ValueError("fit_or_codes: expected a Fit or a pair (z_exp, z_id)") from None
        z_exp = np.ascontiguousarray(np.asarray(z_exp, dtype=np.float32).reshape(-1))
        z_id = np.ascontiguousarray(np.asarray(z_id, dtype=np.float32).reshape(-1))
        d, g = self._native._sdf_codes(_rows(points, "points"), z_exp, z_id, bool(gradients))
        return (d, g) if gradients else d

    def __repr__(self) -> str:
        return repr(self._native)


def load_model(name_or_path: Optional[Union[str, os.PathLike]] = None) -> Model:
    """A shipped model by name (``ict-v5``, the default) or a training run's directory."""
    arg = None if name_or_path is None else os.fspath(name_or_path)
    return Model(_imface.load_model(arg))


def available_models() -> list:
    """The shipped models ``load_model`` finds by name."""
    return list(_imface.available_models())


def evaluate(
    pred_vertices: Any,
    pred_faces: Any,
    gt_vertices: Any,
    gt_faces: Any,
    *,
    points: int = 150_000,
    seed: int = 0,
    threshold_mm: float = 1.0,
    mm_per_unit: float = 1.0,
    icp: bool = True,
) -> dict:
    """``imface eval``'s figures for one reconstruction against its ground truth: Chamfer
    distance and F-score after the authors' rigid ICP, over the openings excluded and within
    the scan, the robust alignment's, the normal error (the keys of its metrics.json).
    ``mm_per_unit``: the meshes' unit (1 for mm, 100 for the model's normalised frame)."""
    pv, pf = _mesh(pred_vertices, pred_faces, "the reconstruction")
    gv, gf = _mesh(gt_vertices, gt_faces, "the ground truth")
    result = json.loads(
        _imface.evaluate(
            pv,
            pf,
            gv,
            gf,
            points=int(points),
            seed=int(seed),
            threshold_mm=float(threshold_mm),
            mm_per_unit=float(mm_per_unit),
            icp=bool(icp),
        )
    )
    for key in ("id", "pred", "gt"):
        result.pop(key, None)
    return result


def preprocess(
    vertices: Any,
    faces: Any,
    landmarks: Any,
    *,
    config: Optional[Union[str, os.PathLike]] = None,
    seed: int = 0,
) -> dict:
    """``imface preprocess`` of one scan (vertices in mm, 5 or 68 landmarks): a dict of
    ``surface`` (N, 6), ``free`` (M, 7), the pseudo-watertight mesh ``vertices`` and ``faces``,
    the five ``landmarks`` (all normalised) and the ``frame`` that maps the scan there."""
    v, f = _mesh(vertices, faces, "the scan")
    cfg = None if config is None else os.fspath(config)
    return _imface.preprocess(v, f, _rows(landmarks, "landmarks"), config=cfg, seed=int(seed))
