"""The one error tree of headrig.

Every error a user can meet derives from :class:`HeadrigError`; the CLI turns these into a one-line
message and exit code 1. Messages say what was expected and what was found, e.g.
``URG reply to 'MD0044072501': line 7 checksum 'X' != computed 'Q'``.
"""

from __future__ import annotations


class HeadrigError(Exception):
    """Root of every error headrig raises on purpose."""


class ConfigError(HeadrigError):
    """A rig config, scene file or command-line value is wrong (names the key and the file)."""


class DeviceError(HeadrigError):
    """A device could not be opened, stopped answering, or was unplugged."""


class DeviceOpenError(DeviceError):
    """The device at a URL could not be opened or did not identify itself as expected."""


class DeviceDisconnectedError(DeviceError):
    """An open device went away (unplugged, port closed, I/O error)."""


class ProtocolError(HeadrigError):
    """Bytes from a device do not follow its protocol (framing, checksum, length, status)."""


class ChecksumError(ProtocolError):
    """A frame or line failed its check character / checksum."""


class UnsupportedDeviceError(ConfigError):
    """The config names a device whose protocol headrig cannot speak (says what to do instead)."""


class RecordingError(HeadrigError):
    """Writing a recording failed (disk full, permission, closed writer)."""


class DiskFullError(RecordingError):
    """The disk holding the recording is full; closed parts stay valid."""


class ReplayError(HeadrigError):
    """A log cannot be read or replayed (not an MCAP, no usable channels, bad schema)."""


class TruncatedLogError(ReplayError):
    """A log ends mid-record (power loss, SIGKILL); everything before the cut is still usable."""


class CalibrationError(HeadrigError):
    """A calibration file is malformed or a calibration run could not converge."""


class ModelError(HeadrigError):
    """A modeler could not produce a model from its input ("cannot model: ...")."""
