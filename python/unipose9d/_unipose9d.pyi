"""Type stubs of the compiled module (python/src/lib.rs)."""

from os import PathLike
from typing import Any, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

__version__: str

_Path = Union[str, "PathLike[str]"]
_Intrinsics = Union[npt.ArrayLike, Tuple[float, float, float, float]]
_Masks = Union[Sequence[npt.NDArray[Any]], npt.NDArray[np.integer[Any]]]

class Estimate:
    """One object's pose (or its failure); arrays are float64 copies."""

    @property
    def ok(self) -> bool: ...
    @property
    def error(self) -> Optional[str]: ...
    @property
    def rotation(self) -> Optional[npt.NDArray[np.float64]]:
        """3x3 rotation, object -> camera."""
    @property
    def translation(self) -> Optional[npt.NDArray[np.float64]]:
        """Box centre in the camera frame (m), shape (3,)."""
    @property
    def size(self) -> Optional[npt.NDArray[np.float64]]:
        """Box size along the object's axes (m), shape (3,)."""
    @property
    def matrix4(self) -> Optional[npt.NDArray[np.float64]]:
        """4x4 homogeneous camera_from_object (size not applied)."""
    @property
    def quaternion_wxyz(self) -> Optional[npt.NDArray[np.float64]]:
        """Rotation as a unit quaternion (w, x, y, z), shape (4,)."""
    @property
    def inlier_ratio(self) -> Optional[float]: ...
    @property
    def weak(self) -> Optional[bool]:
        """Too little RANSAC support for a confident pose."""
    @property
    def confidence(self) -> Optional[float]:
        """Calibrated probability that the pose is within 10 deg and 5 cm (None without a model)."""
    def to_dict(self) -> Dict[str, Any]:
        """The CLI's JSON object for this mask (`unipose9d estimate`, docs/CLI.md)."""

class Estimator:
    """A loaded model; thread-safe, runs on its own thread pool with the GIL released."""

    def __init__(
        self,
        weights: Optional[_Path] = None,
        preset: str = "paper",
        config: Optional[Union[Dict[str, Any], str]] = None,
        threads: Optional[int] = None,
    ) -> None: ...
    @property
    def config(self) -> Dict[str, Any]: ...
    @property
    def model_config(self) -> Dict[str, Any]: ...
    @property
    def kernels(self) -> Dict[str, Any]:
        """What the network runs on: precision, matmul (f32 | avx512-bf16 | amx | bf16-emulated), isa, ops."""
        ...
    @property
    def threads(self) -> int: ...
    @property
    def weights(self) -> str: ...
    def estimate(
        self,
        rgb: npt.NDArray[np.uint8],
        depth: Union[npt.NDArray[np.uint16], npt.NDArray[np.float32]],
        intrinsics: _Intrinsics,
        masks: _Masks,
        depth_scale: float = 1.0,
        seed: Optional[int] = None,
    ) -> List[Estimate]: ...

def read_rgb(path: _Path) -> npt.NDArray[np.uint8]: ...
def read_depth(path: _Path) -> npt.NDArray[np.uint16]: ...
def read_mask(path: _Path) -> npt.NDArray[np.bool_]: ...
def read_intrinsics(
    path: _Path, image_id: Optional[int] = None
) -> Tuple[float, float, float, float]: ...
