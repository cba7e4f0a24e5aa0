"""handkin: a subject-specific kinematic model of the human hand from
skin-marker motion capture (Cerveri et al., Ann. Biomed. Eng. 2005).

The same Rust code as the ``handkin`` command line, with numpy arrays in and
out::

    import handkin
    trial = handkin.read("trial.trc")               # points: (frames, markers, 3) mm
    model = handkin.calibrate(trial)                # the CLI's model, bit for bit
    print(model.center("index_mcp"), model.axis("index_mcp", "flexion"))
    angles = handkin.angles("other-trial.trc", model)   # dict of arrays, degrees

Millimetres everywhere; angles in degrees at the edges; NaN marks a missing
sample or angle. Errors are :class:`HandkinError` subclasses with the command
line's messages; warnings are :class:`HandkinWarning`, issued through
:mod:`warnings`. The GIL is released while the library works.
"""

from ._errors import (
    DtypeError,
    FileError,
    FitError,
    HandkinError,
    HandkinWarning,
    InputError,
    ProtocolError,
)
from ._handkin import (
    DEFAULT_BOOTSTRAP,
    DEFAULT_SEED,
    Model,
    Trial,
    __version__,
    angles,
    axis,
    calibrate,
    center,
    read,
    simulate,
)

__all__ = [
    "DEFAULT_BOOTSTRAP",
    "DEFAULT_SEED",
    "DtypeError",
    "FileError",
    "FitError",
    "HandkinError",
    "HandkinWarning",
    "InputError",
    "Model",
    "ProtocolError",
    "Trial",
    "__version__",
    "angles",
    "axis",
    "calibrate",
    "center",
    "read",
    "simulate",
]
