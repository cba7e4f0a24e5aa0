# Type stubs of the handkin package (the extension handkin._handkin and the
# classes of handkin._errors). The docstrings are in the module: help(handkin).
import os
from typing import Any, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

__version__: str
DEFAULT_SEED: int
DEFAULT_BOOTSTRAP: int

_Path = Union[str, "os.PathLike[str]"]
_Array = npt.NDArray[np.float64]
_Span = Optional[Tuple[Optional[int], Optional[int]]]
_TimeSpan = Optional[Tuple[Optional[float], Optional[float]]]
_Labels = Union[str, Sequence[str]]

class HandkinError(Exception): ...
class FileError(HandkinError): ...
class ProtocolError(HandkinError): ...
class FitError(HandkinError): ...
class InputError(HandkinError, ValueError): ...
class DtypeError(InputError, TypeError): ...
class HandkinWarning(UserWarning): ...

class Trial:
    @staticmethod
    def from_array(
        points: _Array,
        labels: Sequence[str],
        rate_hz: float,
        *,
        source: Optional[str] = None,
        first_frame: int = 1,
    ) -> Trial: ...
    @property
    def points(self) -> _Array: ...
    @property
    def labels(self) -> List[str]: ...
    @property
    def rate_hz(self) -> float: ...
    @property
    def units(self) -> str: ...
    @property
    def source(self) -> str: ...
    @property
    def first_frame(self) -> int: ...
    @property
    def format(self) -> str: ...
    @property
    def software(self) -> Optional[str]: ...
    @property
    def warnings(self) -> List[str]: ...
    @property
    def n_frames(self) -> int: ...
    @property
    def n_markers(self) -> int: ...
    @property
    def time(self) -> _Array: ...
    def __len__(self) -> int: ...

class Model:
    @staticmethod
    def load(path: _Path) -> Model: ...
    @staticmethod
    def from_dict(content: Dict[str, Any]) -> Model: ...
    def to_dict(self) -> Dict[str, Any]: ...
    def to_json(self) -> str: ...
    def save(self, path: _Path) -> None: ...
    def center(self, joint: str, *, in_parent: bool = False) -> _Array: ...
    def axis(self, joint: str, dof: str = "flexion", *, in_parent: bool = False) -> _Array: ...
    def center_region(self, joint: str) -> Optional[Dict[str, Any]]: ...
    def axis_region(self, joint: str, dof: str = "flexion") -> Optional[Dict[str, Any]]: ...
    @property
    def joints(self) -> List[str]: ...
    @property
    def side(self) -> str: ...
    @property
    def method(self) -> str: ...
    @property
    def protocol(self) -> str: ...
    @property
    def reference_frame(self) -> int: ...
    @property
    def warnings(self) -> List[str]: ...
    @property
    def handkin_version(self) -> str: ...
    @property
    def path(self) -> Optional[str]: ...

def read(path: _Path) -> Trial: ...
def calibrate(
    trial: Union[Trial, _Path],
    protocol: Optional[_Path] = None,
    method: Optional[str] = None,
    lowpass: Optional[float] = None,
    bootstrap: int = 50,
    seed: Optional[int] = None,
    *,
    side: Optional[str] = None,
    frames: _Span = None,
    time: _TimeSpan = None,
    fill_gaps: Optional[int] = None,
    keep_faults: bool = False,
    target_center_mm: Optional[float] = None,
    target_axis_deg: Optional[float] = None,
    free_tm_angle: bool = False,
    wrist_abduction: str = "fitted",
    hinge_axes: str = "rotations",
    ball_centers: str = "poses",
) -> Model: ...
def angles(
    trial: Union[Trial, _Path],
    model: Union[Model, _Path],
    *,
    lowpass: Optional[float] = None,
    frames: _Span = None,
    time: _TimeSpan = None,
    fill_gaps: Optional[int] = None,
    keep_faults: bool = False,
) -> Dict[str, _Array]: ...
def center(
    trial: Union[Trial, _Path],
    markers: _Labels,
    frame_markers: Optional[_Labels] = None,
    method: str = "esm",
    seed: Optional[int] = None,
    bootstrap: int = 0,
    *,
    lowpass: Optional[float] = None,
    frames: _Span = None,
    time: _TimeSpan = None,
    fill_gaps: Optional[int] = None,
    keep_faults: bool = False,
) -> Dict[str, Any]: ...
def axis(
    trial: Union[Trial, _Path],
    markers: _Labels,
    frame_markers: Optional[_Labels] = None,
    method: str = "esm",
    seed: Optional[int] = None,
    *,
    lowpass: Optional[float] = None,
    frames: _Span = None,
    time: _TimeSpan = None,
    fill_gaps: Optional[int] = None,
    keep_faults: bool = False,
) -> Dict[str, Any]: ...
def simulate(
    seed: Optional[int] = None,
    noise: float = 1.0,
    artifact: float = 1.0,
    *,
    noise_model: str = "half",
    motion: str = "phased",
    subject: Optional[int] = None,
    side: str = "right",
    duration: float = 15.0,
    rate: float = 100.0,
) -> Tuple[Trial, Model]: ...
