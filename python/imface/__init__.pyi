import os
from typing import Any, Iterable, Mapping, Optional, Sequence, Tuple, Union, overload

import numpy as np
import numpy.typing as npt

ArrayLike = npt.ArrayLike
PathLike = Union[str, os.PathLike]
Frame = Tuple[Tuple[float, float, float, float], Tuple[float, float, float], float]

__all__ = ["Fit", "Model", "available_models", "evaluate", "load_model", "preprocess"]

class Fit:
    @property
    def name(self) -> str: ...
    @property
    def z_exp(self) -> npt.NDArray[np.float32]: ...
    @property
    def z_id(self) -> npt.NDArray[np.float32]: ...
    @property
    def codes(self) -> npt.NDArray[np.float32]: ...
    @property
    def neutral(self) -> bool: ...
    @property
    def landmarks(self) -> npt.NDArray[np.float64]: ...
    @property
    def frame(self) -> Frame: ...
    @property
    def refined(self) -> bool: ...
    @property
    def record(self) -> dict: ...
    def mesh(
        self, resolution: int = 256, frame: str = "scan"
    ) -> Tuple[npt.NDArray[np.float64], npt.NDArray[np.int64]]: ...
    def scan(self, frame: str = "scan") -> Tuple[npt.NDArray[np.float64], npt.NDArray[np.int64]]: ...
    @overload
    def sdf(
        self, points: ArrayLike, gradients: bool = False, frame: str = "scan"
    ) -> npt.NDArray[np.float64]: ...
    @overload
    def sdf(
        self, points: ArrayLike, gradients: bool, frame: str = "scan"
    ) -> Tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]: ...
    def save(self, directory: PathLike) -> None: ...

ScanLike = Union[Mapping[str, Any], Sequence[Any], Any]

class Model:
    @property
    def path(self) -> str: ...
    @property
    def fingerprint(self) -> str: ...
    @property
    def code_dim(self) -> int: ...
    def fit(
        self,
        vertices: Any,
        faces: Optional[ArrayLike] = None,
        landmarks: Optional[ArrayLike] = None,
        *,
        name: str = "scan/face",
        steps: Optional[int] = None,
        codes_only: bool = False,
        refine: Union[None, bool, int] = None,
        settings: Optional[Mapping[str, Any]] = None,
        progress: bool = True,
    ) -> Fit: ...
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
    ) -> list[Optional[Fit]]: ...
    def sdf(
        self,
        points: ArrayLike,
        fit_or_codes: Union[Fit, Tuple[ArrayLike, ArrayLike]],
        gradients: bool = False,
        frame: Optional[str] = None,
    ) -> Any: ...

def load_model(name_or_path: Optional[PathLike] = None) -> Model: ...
def available_models() -> list[str]: ...
def evaluate(
    pred_vertices: Any,
    pred_faces: Optional[ArrayLike],
    gt_vertices: Any,
    gt_faces: Optional[ArrayLike],
    *,
    points: int = 150_000,
    seed: int = 0,
    threshold_mm: float = 1.0,
    mm_per_unit: float = 1.0,
    icp: bool = True,
) -> dict[str, Any]: ...
def preprocess(
    vertices: Any,
    faces: Optional[ArrayLike],
    landmarks: ArrayLike,
    *,
    config: Optional[PathLike] = None,
    seed: int = 0,
) -> dict[str, Any]: ...
