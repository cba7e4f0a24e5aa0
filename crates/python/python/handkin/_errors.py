"""The exceptions and the warning class of handkin.

Every error of the library reaches Python as a subclass of
:class:`HandkinError`, with the message the command line prints.
"""


class HandkinError(Exception):
    """Base class of every error handkin raises."""


class FileError(HandkinError):
    """A file could not be read or written, or is not what it should be
    (a marker file the readers refuse, a model file that is not a model)."""


class ProtocolError(HandkinError):
    """The protocol, or the markers it or the model names, do not fit the
    trial: a bad protocol file, markers missing from the trial, a protocol
    the chosen method cannot serve."""


class FitError(HandkinError):
    """An estimator refused the data: too few frames, collinear markers,
    too little motion, a fit that did not converge."""


class InputError(HandkinError, ValueError):
    """A bad argument: an unknown method or joint, a value out of range,
    an array of the wrong shape or with infinite values."""


class DtypeError(InputError, TypeError):
    """An array of the wrong dtype (handkin takes float64 arrays)."""


class HandkinWarning(UserWarning):
    """A warning of handkin: something the data or the fit did that a user
    can act on (the command line prints these as ``warning: ...``)."""
